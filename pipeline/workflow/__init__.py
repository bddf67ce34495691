"""How stages become a Snakemake workflow: the declaration of a stage (:mod:`.declare`), the
registry of every declared stage and the config model made of their sections (:mod:`.registry`),
reading a run's config files and overrides (:mod:`.configfiles`), the plan of a run
(:mod:`.plan`) with the content fingerprints of a user's files (:mod:`.fingerprints`), the import
closure that gives a job its code inputs (:mod:`.closure`), the run lock of a working directory
(:mod:`.lock`), the config check (:mod:`.check`), the one entry point every rule runs
(:mod:`.run`) and what a job is and how it runs (:mod:`.job`), the warm start of a local run's jobs (:mod:`.warm`) and the prompt end of a
run (:mod:`.ending`), and after a failed job the removal of what later stages built from its
earlier outputs (:mod:`.stale`)."""

__all__ = ["check", "closure", "configfiles", "declare", "ending", "fingerprints", "job", "lock", "plan", "registry", "run", "stale", "warm"]

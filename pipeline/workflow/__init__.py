"""How stages become a Snakemake workflow: the declaration of a stage (:mod:`.declare`), the
registry of every declared stage and the config model made of their sections (:mod:`.registry`),
the plan of a run (:mod:`.plan`), the import closure that gives a job its code inputs
(:mod:`.closure`) and the one entry point every rule runs (:mod:`.run`)."""

__all__ = ["closure", "declare", "plan", "registry", "run"]

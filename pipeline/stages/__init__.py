"""The stages: one module each, holding the models of the config sections it owns, its one
declaration (``STAGE = Stage(...)``, or ``STAGES`` for a family such as the renderer) and its
``run(job)``, which reads, calls the core, writes deliverables and metrics, and records.

The registry imports every module here when a run is planned, so a module imports only what
its declaration needs at its top; what ``run`` computes with is imported inside it.
"""

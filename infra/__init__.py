"""Infrastructure shared by every package and entry point, with no simulator behind it: command lines that refuse bad
input in one line (:mod:`infra.cli`), atomic file writes (:mod:`infra.files`), the machine and provenance recorded in
result files (:mod:`infra.host`), library start-up noise (:mod:`infra.quiet`) and worker processes that end with
their parent (:mod:`infra.processes`). Importing this package imports nothing else."""

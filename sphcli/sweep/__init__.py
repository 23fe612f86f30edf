"""Parameter studies: `sphcli sweep STUDY.toml` runs one base case over a grid and/or list of
parameter values, each member a plain `sphcli run` in its own subprocess and directory, on a
local pool or a Dask cluster, and writes one summary table.

  study.py     the study file: parsing and checks (StudyError)
  members.py   members and their directory names; values as --set overrides
  runner.py    one member: the subprocess, its log, exit code and result row
  metrics.py   the summary's metrics, read back from a run directory
  executors.py where members run: local pool or Dask (the EXECUTORS registry)
  slurm.py     dask-jobqueue SLURM workers from the study's [cluster] table
  summary.py   sweep.csv and sweep.json, rewritten at every change
  progress.py  the progress line on stderr
  driver.py    a whole sweep: plan, resume, run, dry-run listing
"""
from sphcli.sweep.study import Metric, Study, StudyError, load_study

__all__ = ["Metric", "Study", "StudyError", "load_study"]

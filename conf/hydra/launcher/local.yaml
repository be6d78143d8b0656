# Parallel jobs on this machine (pip install -e ".[cluster]"): joblib processes, one torch thread
# each (run.py sets num_threads=1 under joblib unless given). n_jobs: about one job per core, e.g.
# hydra.launcher.n_jobs=8 on 8 cores; with num_threads=2, half as many.
defaults:
  - joblib

n_jobs: -1   # all cores

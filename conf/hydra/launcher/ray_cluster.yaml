# A running Ray cluster (pip install -e ".[ray]"; `ray start --head` on the head node, with the
# same RAY_AUTH_TOKEN exported wherever Ray runs, since Ray 2.5x requires token authentication):
# one Ray task per job, as many at once as the cluster has CPUs. Always sweep with resume=true and
# a fixed hydra.sweep.dir, as on Slurm: re-running the sweep continues what did not finish.
defaults:
  - ray

ray:
  init:
    address: auto               # the cluster that `ray start` brought up (or RAY_ADDRESS)
    object_store_memory: null   # the plugin sets one otherwise, which Ray refuses when connecting
  remote:
    num_cpus: 1                 # CPUs per job; Ray sets OMP_NUM_THREADS (torch's threads) to it

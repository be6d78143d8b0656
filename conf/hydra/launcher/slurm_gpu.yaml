# One GPU per job; run with device=cuda. NOT MEASURED: no GPU run of this stack exists yet, so the
# sizes below are a starting point, not a recommendation (docs, "Sweeps in parallel and
# on clusters").
defaults:
  - slurm

gpus_per_node: 1
cpus_per_task: 4          # physics of the batch's environments runs on the CPU
mem_gb: 32
timeout_min: 1440

# One seed batch per core, the fastest use of a CPU node (docs, "Seed batches"): each job asks for
# one CPU and runs one torch thread, so Slurm packs as many jobs on a node as it has cores (a 64-core
# node runs 64 of the grid's 10-seed jobs at once, memory permitting: ask mem_gb x 64 of the node).
defaults:
  - slurm

cpus_per_task: 1
mem_gb: 4                 # peak RSS of an 8-seed SAC batch 1.85 GB (soak); the replay is file-backed, reclaimable
timeout_min: 2880         # SAC 1M frames x 10 seeds on one core: ~41 h in fp32, ~26 h in bf16

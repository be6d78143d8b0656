# The paper's grid on Slurm (pip install -e ".[cluster]"): one job per (algo, task, variant) with
# batch_seeds=10. Always sweep with resume=auto: a preempted or timed-out job is requeued by submitit
# with the same overrides and continues from its last checkpoint. Set partition/account for your site.
defaults:
  - submitit_slurm

cpus_per_task: 2          # a 10-seed batch runs one process on 2 cores (and 2 torch threads)
mem_gb: 12                # 10 seeds x 1M transitions of replay are ~2.6 GB, memory-mapped in the run dir
timeout_min: 2880         # 48 h per attempt; SAC 1M frames x 10 seeds: ~28 h on 2 CPU cores (README)
signal_delay_s: 120       # SIGUSR2 this long before the limit: checkpoint, then submitit requeues
max_num_timeout: 20       # requeues after a timeout or preemption (each resumes from the checkpoint)
array_parallelism: 256
partition: null
setup: []                 # shell lines run before each job, e.g. ["source /path/to/.venv/bin/activate"]
additional_parameters: {}

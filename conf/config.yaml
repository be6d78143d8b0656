# absmask-rl: one training run. Every key is documented in the docs ("Configuration").
defaults:
  - task: cheetah-run
  - distractors: paper
  - mask: critic
  - aux: none         # deepmdp | dbc: the auxiliary-loss baselines (SAC, mask=none)
  - logger: wandb
  - eval: default
  - algo: sac        # last: an algo may override the mask/eval defaults (ppo does)
  - override hydra/help: absmask   # run.py --help: conf/hydra/help/absmask.yaml
  - _self_

seed: 0
plugins: []            # modules imported first (a method, distractor kind or task that registers itself); docs "Extending"
resume: false          # true: continue this job directory (hydra.run.dir / hydra.sweep.dir) from its last checkpoint
overwrite: false       # true: a fresh run in a directory that holds a job trains over it (false: refused)
replay_check: true     # on resume, verify the replay buffer's files against the checkpoint's checksums (false: skip)
batch_seeds: 1         # seeds seed, seed+1, ..., seed+batch_seeds-1 trained together in this process
device: cpu            # cpu | cuda | cuda:N (envs always step on the CPU)
precision: fp32        # fp32 | bf16 (autocast of the updates' networks; SAC and TD3) | auto (bf16 where fast)
compile: false         # true: torch.compile the seed-batched networks (slower on the CPUs measured; docs "Benchmarks")
compile_mode: default  # torch.compile's mode: default | reduce-overhead (CUDA graphs; device=cuda) | max-autotune | max-autotune-no-cudagraphs
total_frames: ${algo.total_frames}
log_interval: 1000     # frames between logged training scalars
num_threads: null      # torch intra-op threads; null: torch's default (one per core)

hydra:
  run:
    dir: outputs/${algo.name}/${task.name}/${mask.mode}/seed${seed}_${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${algo.name}_${task.name}_${mask.mode}_seed${seed}
  job:
    chdir: false

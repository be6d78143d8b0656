"""Train one agent: ``python run.py algo=sac task=reacher-hard mask=critic seed=3``; ten seeds in
one process: ``python run.py task=reacher-hard batch_seeds=10``; continue a preempted job:
``python run.py <same overrides> resume=<job dir>`` (short for ``hydra.run.dir=<job dir>
resume=true``; a ``resume`` that points at no job is refused, naming the latest interrupted one).

``python run.py --help`` lists the config groups and their choices; ``-m`` runs a Hydra sweep.
The same command as ``absmask-run``, which ``pip install`` puts on the path; exit codes and the
rest: :func:`absmask_rl.run.cli.main`.
"""

from absmask_rl.commands import run

if __name__ == "__main__":
    run()

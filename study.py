"""Entry point of the §6 controlled studies, the same command as ``absmask-study``.

    python study.py study=linear_regression
    python study.py study=toy_mdp study.temperature=10
    python study.py -m study=toy_mdp study.temperature=1,10,50

See docs/studies.md for every config key and output file.
"""

from absmask_rl.commands import study

if __name__ == "__main__":
    study()

"""Evaluate trained agents again from their checkpoints: ``python evaluate.py DIR [DIR ...]``, the
same command as ``absmask-evaluate`` (:mod:`absmask_rl.report.evaluate`)."""

from absmask_rl.commands import evaluate

if __name__ == "__main__":
    evaluate()

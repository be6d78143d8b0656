"""The paper's figures and tables from the run directories of sweeps:
``python report.py outputs/multirun/<time> [more dirs] [--out DIR]``, the same command as
``absmask-report`` (:func:`absmask_rl.report.build.main`)."""

from absmask_rl.commands import report

if __name__ == "__main__":
    report()

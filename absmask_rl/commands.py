"""The installed commands, ``pyproject.toml``'s ``[project.scripts]``: ``absmask-run``,
``absmask-evaluate``, ``absmask-report`` and ``absmask-study``; the checkout's ``run.py``,
``evaluate.py``, ``report.py`` and ``study.py`` call the same functions.

Each sets what its tool needs of the process (a headless MuJoCo renderer before dm_control is
imported, matplotlib's file backend) and only then imports the tool: importing the package itself
leaves the process as it was (``tests/test_import_side_effects.py``).
"""

from __future__ import annotations

import sys


def run() -> None:
    """``absmask-run``: train a job, or a sweep with ``-m`` (:func:`absmask_rl.run.cli.main`)."""
    from absmask_rl.run.cli import main

    main()


def evaluate() -> None:
    """``absmask-evaluate DIR [DIR ...]``: evaluate trained agents again from their checkpoints."""
    from absmask_rl.envs import configure

    configure()
    from absmask_rl.report.evaluate import main

    sys.exit(main())


def report() -> None:
    """``absmask-report DIR [DIR ...]``: the paper's figures and tables from run directories."""
    import matplotlib

    from absmask_rl.envs import configure

    configure()  # the saved runs' configs import the task registry, which imports MuJoCo
    matplotlib.use("Agg")  # files only, never a window
    from absmask_rl.report.build import main

    sys.exit(main())


def study() -> None:
    """``absmask-study study=<name>``: one of the §6 controlled studies."""
    import matplotlib

    matplotlib.use("Agg")
    from absmask_rl.studies import main

    main()

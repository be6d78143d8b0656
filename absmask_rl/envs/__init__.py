"""DeepMind Control Suite and Gymnasium MuJoCo envs with distractors, and :func:`configure`, the
MuJoCo set-up for machines without a display, with two known warnings silenced at their source.

Why :func:`configure`: every run builds several dm_control envs, and each build of a model with
the deprecated ``<compiler settotalmass=...>`` attribute (cheetah, among the paper's tasks) logs
MuJoCo's deprecation warning through absl, about a dozen identical lines per run and more in sweeps. On a
machine with the GLFW library but no display, dm_control's default renderer (GLFW) also warns
that ``DISPLAY`` is missing. Both say nothing about the run. Exactly these are silenced: an absl
log filter drops only the ``settotalmass`` message, and with ``MUJOCO_GL`` unset and no display,
MuJoCo renders headless with EGL when its library is present (what a cluster node has), else the
``DISPLAY`` warning alone is filtered. A ``MUJOCO_GL`` the user set is always kept.

:func:`configure` is called by the entry points (``run.py``, ``evaluate.py``, the test suite's
``conftest.py``) before dm_control is imported, since dm_control picks its renderer at import.
Importing this package calls nothing: a library imported by other code leaves their
environment, logging and warnings as they were; code that uses the envs elsewhere calls
:func:`configure` or sets ``MUJOCO_GL`` itself.
"""

from __future__ import annotations

import ctypes.util
import logging
import os
import warnings

SETTOTALMASS = "compiler attribute 'settotalmass' is deprecated"
NO_DISPLAY = r".*The DISPLAY environment variable is missing"


def _drop_settotalmass(record: logging.LogRecord) -> bool:
    """An absl log filter (logging takes a callable): drops MuJoCo's ``settotalmass`` deprecation,
    every other record passes."""
    return SETTOTALMASS not in record.getMessage()


def configure() -> None:
    """Choose a headless renderer where there is no display and silence the two warnings."""
    logging.getLogger("absl").addFilter(_drop_settotalmass)  # added once: addFilter skips a present one
    has_display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    if os.environ.get("MUJOCO_GL") is None and not has_display:
        if ctypes.util.find_library("EGL") is not None:
            os.environ["MUJOCO_GL"] = "egl"
        else:
            warnings.filterwarnings("ignore", message=NO_DISPLAY, module="glfw")

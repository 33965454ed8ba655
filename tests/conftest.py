import os

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

# The suite renders with vtk wherever it runs: "auto" (the renderer
# default) would take gl on a machine with an X display, and a test's
# rendered numbers would then depend on the machine (and on whether its
# worker had rendered with vtk first: uam_drake.sensors.renderer). The
# display is kept for tests/test_renderer.py, which renders gl in a
# process of its own.
_display = os.environ.pop("DISPLAY", None)
if _display:
    os.environ["UAM_DRAKE_TEST_DISPLAY"] = _display


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_scene(rng, n=20, distance=0.8, half_extent=0.1):
    """Random non-planar target points and a camera pose that sees them:
    returns (p_T, X_CT, p_C)."""
    p_T = rng.uniform(-half_extent, half_extent, (n, 3))
    rpy = RollPitchYaw(rng.uniform(-0.4, 0.4, 3))
    p_CT = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05),
                     distance])
    X_CT = RigidTransform(rpy, p_CT)
    return p_T, X_CT, X_CT.multiply(p_T.T).T


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pyproject.toml): one worker per core the process may
    use, at most 8 — each worker holds its own pydrake and renderer
    (about 0.3 GB), and the suite gains little beyond that."""
    import os
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:          # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, 8))

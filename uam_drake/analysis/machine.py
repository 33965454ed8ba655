"""The machine a benchmark ran on, and how fast that machine was that day.

A shared virtual machine's speed moves: this project's 2-core machine ran
the same code at half the speed from one week to the next, Python-bound
code slowing much more than OpenCV. A benchmark's figure is therefore
only comparable with another day's next to the machine's own speed, so
every benchmark JSON under ``analysis/`` carries :func:`MachineInfo`:
platform, cores, load average, and ``reference_us``, four workloads whose
code does not change with the project, timed just before the benchmark:

- ``python_floats``: a pure-Python float loop (2000 iterations of a
  multiply, a square root and a sum), like the 500 Hz loops' math;
- ``numpy_eigh_7x7``: ``numpy.linalg.eigh`` of a 7×7 matrix, a small-array
  numpy call like those of the estimator and controller;
- ``drake_free_fall_step``: one 2 ms step of a discrete MultibodyPlant
  (one free body) through a Drake Simulator: the C++ plant and framework;
- ``opencv_aruco_640x480``: ``cv2.aruco.ArucoDetector.detectMarkers`` on a
  640×480 image of one marker.

Each is the median over rounds, in µs. The speed moves within seconds too:
on that machine, with nothing else running, the Python loop took about
160–170 µs for a few seconds, then about 315–350 µs, and back, several
times a minute (``analysis/machine_speed.py`` traces it). So a benchmark
measures the references again when it ends (:func:`Remeasure`:
``reference_us_after``). The workload functions return
what they computed so that tests can check them against closed forms.
"""

import math
import os
import platform
import time
from pathlib import Path

import numpy as np

FREE_FALL_STEP = 0.002
FREE_FALL_STEPS = 100
EIGH_SIZE = 7


def python_floats(n: int = 2000) -> float:
    """Σ_{i<n} √(i²) in a Python loop: exactly n (n − 1) / 2 (squares of
    integers below 2²⁶ and their roots are exact in double precision)."""
    total = 0.0
    for i in range(n):
        x = float(i)
        total += math.sqrt(x * x)
    return total


def eigh_matrix(size: int = EIGH_SIZE) -> np.ndarray:
    """The (size × size) second-difference matrix tridiag(−1, 2, −1),
    eigenvalues 2 − 2 cos(kπ / (size + 1)), k = 1..size."""
    return (2.0 * np.eye(size) - np.eye(size, k=1) - np.eye(size, k=-1))


def numpy_eigh(matrix: np.ndarray) -> np.ndarray:
    """Eigenvalues (ascending) of the symmetric ``matrix``."""
    return np.linalg.eigh(matrix)[0]


def make_free_fall():
    """A Simulator of one free 1 kg sphere in a discrete MultibodyPlant
    (2 ms steps, gravity 9.81 m/s²). Returns ``(simulator, plant,
    plant_context)``; advancing it by ``FREE_FALL_STEPS`` steps is the
    timed workload."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.multibody.tree import SpatialInertia
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, FREE_FALL_STEP)
    plant.AddRigidBody("ball", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    context = plant.GetMyContextFromRoot(simulator.get_context())
    return simulator, plant, context


def free_fall_steps(simulator, steps: int = FREE_FALL_STEPS) -> None:
    """Advances ``simulator`` by ``steps`` plant steps."""
    context = simulator.get_context()
    simulator.AdvanceTo(context.get_time() + steps * FREE_FALL_STEP)


def make_marker_image():
    """A 640×480 grey image with one 160 px ArUco marker (4×4_50, id 7) on a
    white quiet zone, and the detector. Returns ``(detector, image)``."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, 7, 160)
    image = np.full((480, 640), 128, dtype=np.uint8)
    image[140:340, 220:420] = 255
    image[160:320, 240:400] = marker
    return cv2.aruco.ArucoDetector(dictionary), image


def _median_us(function, calls: int, rounds: int) -> float:
    function()                                        # warm-up
    samples = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(calls):
            function()
        samples.append((time.perf_counter() - start) / calls * 1e6)
    return float(np.median(samples))


def ReferenceTimes(rounds: int = 9) -> dict:
    """The four reference workloads' medians [µs] (module docstring); takes
    about a second."""
    matrix = eigh_matrix()
    simulator, _, _ = make_free_fall()
    detector, image = make_marker_image()
    return dict(
        python_floats=_median_us(python_floats, 5, rounds),
        numpy_eigh_7x7=_median_us(lambda: numpy_eigh(matrix), 50, rounds),
        drake_free_fall_step=_median_us(
            lambda: free_fall_steps(simulator), 1, rounds) / FREE_FALL_STEPS,
        opencv_aruco_640x480=_median_us(
            lambda: detector.detectMarkers(image), 5, rounds))


def _load_average():
    return [round(x, 2) for x in os.getloadavg()]


def MachineInfo(*, reference: bool = True) -> dict:
    """What a benchmark JSON records of its machine: Python, platform,
    processor, cores, load average (1, 5, 15 min) and, unless
    ``reference=False``, ``reference_us`` (:func:`ReferenceTimes`)."""
    info = dict(python=platform.python_version(), system=platform.platform(),
                processor=platform.processor() or platform.machine(),
                cpus=os.cpu_count(),
                load_average=_load_average())
    if reference:
        info["reference_us"] = ReferenceTimes()
    return info


def Remeasure(info: dict) -> dict:
    """Adds to a :func:`MachineInfo` dict, at the end of a benchmark, the
    reference times and load average then (``reference_us_after``,
    ``load_average_after``); returns ``info``."""
    info["reference_us_after"] = ReferenceTimes()
    info["load_average_after"] = _load_average()
    return info


def WriteMeasured(results: dict, path) -> Path:
    """Writes a benchmark's ``results`` (with its :func:`MachineInfo` under
    "machine", remeasured now: :func:`Remeasure`) to ``path`` as strict
    JSON, making the folder; says where on stdout. Returns the path."""
    from uam_drake.logfile import JsonText
    Remeasure(results["machine"])
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(JsonText(results))
    print(f"wrote {out}")
    return out


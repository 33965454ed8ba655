"""The benchmarks' machine reference (uam_drake.analysis.machine): each
workload computes what it claims, checked against closed forms."""

import math

import numpy as np

from uam_drake.analysis import machine


def test_python_floats_is_the_sum_of_the_integers():
    for n in (0, 1, 7, 2000):
        assert machine.python_floats(n) == n * (n - 1) / 2


def test_numpy_eigh_gives_the_second_difference_spectrum():
    size = machine.EIGH_SIZE
    expected = [2.0 - 2.0 * math.cos(k * math.pi / (size + 1))
                for k in range(1, size + 1)]
    np.testing.assert_allclose(
        machine.numpy_eigh(machine.eigh_matrix()), expected, atol=1e-12)


def test_free_fall_steps_fall_at_g():
    simulator, plant, context = machine.make_free_fall()
    for k in (1, 2):
        machine.free_fall_steps(simulator)
        t = k * machine.FREE_FALL_STEPS * machine.FREE_FALL_STEP
        assert math.isclose(simulator.get_context().get_time(), t,
                            rel_tol=1e-12)
        v = plant.GetVelocities(context)
        # [ω (3), v (3)] of the free body: no rotation, v_z = −g t.
        np.testing.assert_allclose(v, [0, 0, 0, 0, 0, -9.81 * t],
                                   atol=1e-9)


def test_the_marker_image_shows_its_marker_where_it_was_drawn():
    detector, image = machine.make_marker_image()
    assert image.shape == (480, 640)
    corners, ids, _ = detector.detectMarkers(image)
    assert ids is not None and ids.ravel().tolist() == [7]
    # The 160 px marker drawn at rows 160..319, columns 240..399.
    np.testing.assert_allclose(
        corners[0][0], [[240, 160], [399, 160], [399, 319], [240, 319]],
        atol=1.0)


def test_machine_info_records_platform_load_and_reference_times():
    info = machine.MachineInfo()
    assert info["cpus"] >= 1 and len(info["load_average"]) == 3
    assert info["python"].startswith("3.")
    reference = info["reference_us"]
    assert set(reference) == {"python_floats", "numpy_eigh_7x7",
                              "drake_free_fall_step", "opencv_aruco_640x480"}
    assert all(math.isfinite(x) and x > 0.0 for x in reference.values())
    assert "reference_us" not in machine.MachineInfo(reference=False)


def test_remeasure_adds_the_times_at_the_end():
    info = machine.MachineInfo(reference=False)
    assert machine.Remeasure(info) is info
    assert set(info["reference_us_after"]) == {
        "python_floats", "numpy_eigh_7x7", "drake_free_fall_step",
        "opencv_aruco_640x480"}
    assert len(info["load_average_after"]) == 3

"""notebooks/tutorial.ipynb: committed without outputs, and executed
headless (nbclient, a real ipykernel) with outputs that hold the mission's
and the comparison's values."""

import re
from pathlib import Path

import nbformat
import pytest

from uam_drake.scenario import LoadScenario

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "tutorial.ipynb"


def read_notebook():
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(notebook)
    return notebook


def test_committed_notebook_has_no_outputs():
    # (Strip a notebook run in Jupyter with
    # `jupyter nbconvert --clear-output --inplace notebooks/tutorial.ipynb`.)
    cells = [c for c in read_notebook().cells if c.cell_type == "code"]
    assert cells
    for cell in cells:
        assert cell.outputs == [], cell.source[:80]
        assert cell.execution_count is None, cell.source[:80]


def tagged(notebook, tag):
    """The text a tagged cell printed."""
    [cell] = [c for c in notebook.cells
              if tag in c.get("metadata", {}).get("tags", [])]
    return "".join(o.get("text", "") for o in cell.outputs
                   if o.output_type == "stream")


def test_tutorial_notebook_executes(tmp_path):
    from nbclient import NotebookClient

    notebook = read_notebook()
    # Raises CellExecutionError (with the traceback) on a failing cell.
    NotebookClient(notebook, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in notebook.cells for o in c.get("outputs", [])
              if o.output_type == "error"]
    assert not errors

    # The diagram: drawn by dot where it is installed, else its wires
    # listed, as many as the count it states, the supervisor's commands
    # into the station among them.
    diagram = tagged(notebook, "diagram")
    if "rendered with Graphviz's dot" in diagram:
        [cell] = [c for c in notebook.cells
                  if "diagram" in c.metadata.get("tags", [])]
        assert any("image/svg+xml" in o.get("data", {}) for o in cell.outputs)
    else:
        wires = re.findall(r"^  (\S+)  ->  (\S+)$", diagram, re.M)
        stated = int(re.search(r"^(\d+) connections", diagram, re.M)[1])
        assert len(wires) == stated > 10
        for port in ("base_velocity_command", "arm_velocity_command"):
            assert (f"MissionSupervisor.{port}", f"uam_station.{port}") \
                in wires

    mission = dict(re.findall(r"^(\w+)\s+(\S+)$", tagged(notebook, "mission"),
                              re.M))
    assert mission["success"] == "True"
    assert float(mission["final_position_error"]) < 0.05
    # The focal length estimated from a 20 % wrong start.
    assert float(mission["focal_length_estimate"]) == pytest.approx(
        float(mission["focal_length_true"]), rel=0.01)

    # Three figures: the pose error, the stability, the I S pose error.
    images = [o for c in notebook.cells for o in c.get("outputs", [])
              if "image/png" in o.get("data", {})]
    assert len(images) >= 3

    lines = tagged(notebook, "comparison").splitlines()
    assert lines[0].split()[1:] == ["I", "S", "G", "L", "I", "S"]
    table = {line.split()[0]: line.split()[1:] for line in lines[1:]}
    assert table["success"] == ["True", "True"]
    assert table["hurwitz"] == ["True", "True"]
    full, servo_only = (float(v) for v in table["max_real_eigenvalue"])
    # With the servo the only level below safety, Eq. 29's A is −λ_S I.
    gain = LoadScenario("default.yaml").servo.gain
    assert servo_only == pytest.approx(-gain, rel=1e-4)
    # The lower tasks add slower (but still decaying) modes.
    assert -gain < full < 0.0
    # The CoG task keeps the arm's CoG closer under the vehicle.
    full_cog, servo_only_cog = (float(v) for v in table["cog_offset_m"])
    assert full_cog < 0.5 * servo_only_cog

"""uam_drake's LeafSystem base: the simulator's witness-function queries
after every unrestricted update (every MultibodyPlant step) no longer make
pybind11 look a missing attribute up each time, and witness functions
defined in Python still work."""

import ast
import importlib
from pathlib import Path

import pydrake.systems.framework as framework
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import (
    DiagramBuilder, UnrestrictedUpdateEvent, WitnessFunctionDirection)

from uam_drake.leaf_system import LeafSystem

PACKAGE = Path(__file__).resolve().parents[1] / "uam_drake"


def _stepper(base):
    """A system of ``base`` with an unrestricted update every 10 ms (what
    the plant's step does) that records the attributes it is asked for and
    does not have."""

    class Stepper(base):
        def __init__(self):
            super().__init__()
            self.missing = []
            self.DeclareAbstractState(AbstractValue.Make(0))
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                0.01, 0.0, lambda context, state: None)

        def __getattr__(self, name):
            self.__dict__.setdefault("missing", []).append(name)
            raise AttributeError(name)

    return Stepper()


def _simulate(system, duration=0.5):
    builder = DiagramBuilder()
    builder.AddSystem(system)
    simulator = Simulator(builder.Build())
    simulator.get_mutable_context().SetAccuracy(1e-6)
    simulator.AdvanceTo(duration)
    return simulator


def test_witness_queries_look_nothing_up_after_the_first():
    drake_system = _stepper(framework.LeafSystem)
    _simulate(drake_system)
    # pydrake's own base: one failed lookup per unrestricted update.
    assert drake_system.missing.count("DoGetWitnessFunctions") >= 50
    ours = _stepper(LeafSystem)
    simulator = _simulate(ours)
    assert simulator.get_num_unrestricted_updates() >= 50
    assert "DoGetWitnessFunctions" not in ours.missing


def test_witness_functions_defined_in_python_still_trigger():
    class Crossing(LeafSystem):
        """A witness on t − 0.25 whose event counts its triggers."""

        def __init__(self):
            super().__init__()
            self.triggered = []
            self.DeclareAbstractState(AbstractValue.Make(0))
            self.DeclareContinuousState(1)   # witnesses need integration
            self._witness = self.MakeWitnessFunction(
                "t = 0.25", WitnessFunctionDirection.kCrossesZero,
                lambda context: context.get_time() - 0.25,
                UnrestrictedUpdateEvent(
                    lambda context, event, state:
                        self.triggered.append(context.get_time())))

        def DoGetWitnessFunctions(self, context):
            return [self._witness]

        def DoCalcTimeDerivatives(self, context, derivatives):
            derivatives.get_mutable_vector().SetFromVector([1.0])

    system = Crossing()
    _simulate(system)
    assert len(system.triggered) == 1
    assert abs(system.triggered[0] - 0.25) < 1e-6


def test_every_python_leaf_system_of_the_package_uses_the_base():
    """Each class in uam_drake deriving from pydrake's LeafSystem does so
    through uam_drake.leaf_system.LeafSystem."""
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        classes = [node.name for node in ast.walk(tree)
                   if isinstance(node, ast.ClassDef)]
        if not classes:
            continue
        module = importlib.import_module(".".join(
            path.relative_to(PACKAGE.parent).with_suffix("").parts))
        for name in classes:
            cls = getattr(module, name, None)
            if isinstance(cls, type) and issubclass(
                    cls, framework.LeafSystem) and cls is not LeafSystem \
                    and not issubclass(cls, LeafSystem):
                offenders.append(f"{path.name}:{name}")
    assert offenders == []

"""The base of the package's Python systems: pydrake's ``LeafSystem`` with
one lookup fewer per simulator step.

Drake's simulator asks every system for its witness functions after each
unrestricted update, and the MultibodyPlant's discrete step is one: every
plant step. For a Python system pybind11 then looks the Python override of
the C++ virtual ``DoGetWitnessFunctions`` up by name. pydrake binds no
attribute of that name, so each lookup raises and clears an
``AttributeError``, and pybind11 remembers "not overridden" only when a
lookup finds a C++ function. :class:`LeafSystem` gives the name such a
function (a builtin that is never called): the first lookup is remembered
and every later query runs Drake's default, no witness functions, at once.
A subclass that does define ``DoGetWitnessFunctions`` overrides it as
usual.
"""

from pydrake.systems.framework import LeafSystem as _DrakeLeafSystem


class LeafSystem(_DrakeLeafSystem):
    """pydrake's ``LeafSystem``; see the module docstring."""

    # Not a method: a builtin, which pybind11 takes for an inherited C++
    # function (no Python override) and caches as such.
    DoGetWitnessFunctions = len

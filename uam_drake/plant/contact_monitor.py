"""Collision counting: contact events between the UAM and anything but the
ground under its feet, read from the MultibodyPlant's contact results.

An *event* is the rising edge of one contact pair (a pair of collision
geometries, one of the UAM's and one that is not): a pair that stays in
contact over many plant steps is one event; a pair that separates for
longer than the release time (0.1 s) and touches again is two (shorter
gaps — the chatter of a touch-down on point contact, a few steps apart —
are one event). The feet on the ground are not collisions (take-off
and landing); a foot on the rig or an obstacle, the arm, the body or a
rotor disc touching anything (the ground included) is."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem


#: A pair apart for longer than this [s] touches again as a new event.
RELEASE_TIME = 0.1


def contact_rising_edges(last_contact: dict, current, t: float,
                         release: float = RELEASE_TIME):
    """(new events, updated ``last_contact``): the pairs of ``current``
    (in contact at time ``t``) that were not in contact within ``release``
    before ``t`` (sorted), and {pair: last time in contact} with the
    current pairs at ``t``."""
    new = sorted(pair for pair in current
                 if t - last_contact.get(pair, -np.inf) > release)
    updated = dict(last_contact)
    updated.update((pair, t) for pair in current)
    return new, updated


def offending_pairs(pairs, uam_ids, allowed) -> frozenset:
    """The contact pairs (id_A, id_B) that are collisions: one geometry is
    the UAM's, the pair is not in ``allowed`` (unordered pairs). Pairs are
    returned as sorted tuples so (a, b) and (b, a) are one pair."""
    out = set()
    for a, b in pairs:
        key = tuple(sorted((a, b)))
        if (a in uam_ids) != (b in uam_ids) and key not in allowed:
            out.add(key)
    return frozenset(out)


def _key(geometry) -> int:
    """A GeometryId's integer value (the state holds plain values)."""
    return geometry if isinstance(geometry, int) else geometry.get_value()


class ContactMonitor(LeafSystem):
    """Counts collision events from the plant's contact results.

    .. pydrake_system::

        name: ContactMonitor
        input_ports:
        - contact_results
        output_ports:
        - collisions

    ``collisions`` (2): the number of events so far and the number of
    offending pairs in contact at the last sample. Sampled every ``period``
    [s] (the plant's step: a contact lasting one step is seen). The state
    also keeps the event list, (time, geometry name, geometry name) per
    event, read with :meth:`Events`.

    ``uam_ids``: the UAM's collision geometries; ``allowed``: the pairs
    that never count (each foot with the ground); ``names``: id → name for
    the event list (geometries as GeometryId or its integer value)."""

    def __init__(self, uam_ids, allowed, names: dict, period: float):
        super().__init__()
        self.set_name("ContactMonitor")
        self._uam = frozenset(_key(g) for g in uam_ids)
        self._allowed = frozenset(tuple(sorted(map(_key, p)))
                                  for p in allowed)
        self._names = {_key(g): name for g, name in names.items()}
        self._results = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        # (events: tuple of (t, name_a, name_b), {pair: last time in
        # contact}, pairs in contact now).
        self._state = self.DeclareAbstractState(
            AbstractValue.Make((tuple(), {}, frozenset())))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0,
                                                    self._update)
        self.DeclareVectorOutputPort("collisions", 2, self._output,
                                     {self.abstract_state_ticket(self._state)})

    def _update(self, context, state):
        results = self._results.Eval(context)
        pairs = []
        for i in range(results.num_point_pair_contacts()):
            pp = results.point_pair_contact_info(i).point_pair()
            pairs.append((pp.id_A.get_value(), pp.id_B.get_value()))
        for i in range(results.num_hydroelastic_contacts()):
            surface = results.hydroelastic_contact_info(i).contact_surface()
            pairs.append((surface.id_M().get_value(),
                          surface.id_N().get_value()))
        events, last, _ = context.get_abstract_state(0).get_value()
        current = offending_pairs(pairs, self._uam, self._allowed)
        t = float(context.get_time())
        new, last = contact_rising_edges(last, current, t)
        events = events + tuple(
            (t, self._names.get(a, str(a)), self._names.get(b, str(b)))
            for a, b in new)
        state.get_mutable_abstract_state(0).set_value((events, last,
                                                       current))

    def _output(self, context, output):
        events, _, current = context.get_abstract_state(0).get_value()
        output.SetFromVector(np.array([len(events), len(current)], float))

    def Events(self, context) -> list:
        """[(time [s], geometry, geometry)] of every event so far."""
        return list(context.get_abstract_state(0).get_value()[0])


def AddContactMonitor(builder, parts, period: float) -> ContactMonitor:
    """A ContactMonitor on ``parts`` (:class:`UamPlant`, discrete, with a
    scene graph), connected to the plant's contact results: every UAM
    collision geometry counts, except the feet (geometries whose name
    contains "foot") on the ground."""
    plant = parts.plant
    inspector = parts.scene_graph.model_inspector()
    uam_ids, feet = [], []
    for body_index in plant.GetBodyIndices(parts.uam):
        for g in plant.GetCollisionGeometriesForBody(plant.get_body(
                body_index)):
            uam_ids.append(g)
            if "foot" in inspector.GetName(g):
                feet.append(g)
    names = {g: inspector.GetName(g)
             for g in inspector.GetAllGeometryIds()}
    allowed = [(foot, parts.ground_id) for foot in feet]
    monitor = builder.AddSystem(ContactMonitor(uam_ids, allowed, names,
                                               period))
    builder.Connect(plant.get_contact_results_output_port(),
                    monitor.GetInputPort("contact_results"))
    return monitor

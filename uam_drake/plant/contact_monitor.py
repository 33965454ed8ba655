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

from uam_drake.leaf_system import LeafSystem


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
    [s] (the plant's step: a contact lasting one step is seen). The
    discrete state holds, per candidate pair (a UAM geometry with any other
    geometry, but the ``allowed`` pairs), the last time in contact, the
    number of events and the time of its first event, and how many pairs
    are in contact now; :meth:`Events` lists the pairs that had events.

    ``uam_ids``: the UAM's collision geometries; ``other_ids``: every other
    collision geometry; ``allowed``: the pairs that never count (each foot
    with the ground); ``names``: id → name for :meth:`Events` (geometries
    as GeometryId or its integer value)."""

    def __init__(self, uam_ids, other_ids, allowed, names: dict,
                 period: float):
        super().__init__()
        self.set_name("ContactMonitor")
        self._uam = frozenset(_key(g) for g in uam_ids)
        allowed = frozenset(tuple(sorted(map(_key, p))) for p in allowed)
        self._pairs = sorted(
            key for key in (tuple(sorted((u, _key(o)))) for u in self._uam
                            for o in other_ids)
            if key not in allowed)
        self._allowed = allowed
        self._index = {pair: k for k, pair in enumerate(self._pairs)}
        self._names = {_key(g): name for g, name in names.items()}
        P = len(self._pairs)
        self._P = P
        self._results = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        # [last contact time (P), events (P), first event time (P),
        #  how many pairs are in contact now (1)].
        initial = np.concatenate((np.full(P, -1e9), np.zeros(P),
                                  np.full(P, -1.0), np.zeros(1)))
        self._state = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "collisions", 2, self._output,
            {self.discrete_state_ticket(self._state)})

    def _update(self, context, discrete_state):
        # It runs at every plant step: the common case (nothing touching,
        # before or now) returns after three calls into Drake. The
        # discrete state comes in holding the current values, so returning
        # without writing leaves it unchanged.
        results = self._results.Eval(context)
        num_points = results.num_point_pair_contacts()
        num_surfaces = results.num_hydroelastic_contacts()
        x = discrete_state.get_value(self._state)
        if num_points == 0 and num_surfaces == 0 and x[-1] == 0.0:
            return
        pairs = []
        for i in range(num_points):
            pp = results.point_pair_contact_info(i).point_pair()
            pairs.append((pp.id_A.get_value(), pp.id_B.get_value()))
        for i in range(num_surfaces):
            surface = results.hydroelastic_contact_info(i).contact_surface()
            pairs.append((surface.id_M().get_value(),
                          surface.id_N().get_value()))
        current = offending_pairs(pairs, self._uam, self._allowed)
        current = [pair for pair in current if pair in self._index]
        P = self._P
        if not current and x[-1] == 0.0:
            return          # nothing touching, before or now: no change
        last = dict((self._pairs[k], x[k]) for k in np.flatnonzero(
            x[:P] > -1e9))
        t = float(context.get_time())
        new, _ = contact_rising_edges(last, current, t)
        y = x.copy()
        for pair in current:
            y[self._index[pair]] = t
        for pair in new:
            k = self._index[pair]
            if y[P + k] == 0.0:
                y[2 * P + k] = t
            y[P + k] += 1.0
        y[-1] = len(current)
        discrete_state.get_mutable_vector(self._state).SetFromVector(y)

    def _output(self, context, output):
        x = context.get_discrete_state(self._state).get_value()
        P = self._P
        output.SetFromVector([x[P:2 * P].sum(), x[-1]])

    def Events(self, context) -> list:
        """[(time of the first event [s], geometry, geometry, number of
        events)] of every pair with events, by time."""
        x = context.get_discrete_state(self._state).get_value()
        P = self._P
        out = [(float(x[2 * P + k]), self._names.get(a, str(a)),
                self._names.get(b, str(b)), int(x[P + k]))
               for k, (a, b) in enumerate(self._pairs) if x[P + k] > 0]
        return sorted(out)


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
    from pydrake.geometry import Role
    proximity = inspector.GetAllGeometryIds(Role.kProximity)
    others = [g for g in proximity if g not in set(uam_ids)]
    names = {g: inspector.GetName(g) for g in proximity}
    allowed = [(foot, parts.ground_id) for foot in feet]
    monitor = builder.AddSystem(ContactMonitor(uam_ids, others, allowed,
                                               names, period))
    builder.Connect(plant.get_contact_results_output_port(),
                    monitor.GetInputPort("contact_results"))
    return monitor

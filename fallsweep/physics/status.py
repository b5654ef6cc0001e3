"""Status codes of a simulated fall (failures are data): the reductions set one per fall
inside the scan (fallsweep.physics.reductions), the results table names it.  Pure Python."""

#: index = status code; "ok" came to rest, "unstable" diverged (NaN or runaway speed),
#: "penetration" sank deeper than the contact law represents, "not_at_rest" still moving at the
#: end, "airborne" still in the air at the end (no segment touches the floor, platform, wall or
#: railing at the last step, the body never reached the floor, every segment above it: the fall
#: has not ended, its final.* columns are a point of its flight; reductions.airborne,
#: docs/decisions.md S1)
STATUS = ("ok", "unstable", "penetration", "not_at_rest", "airborne")
#: statuses that never count as a match nor as a trusted final state: the inverse search drops
#: them from its ranking and posterior, reports and plots count them apart
FLAGGED_STATUS = ("unstable", "penetration", "airborne")

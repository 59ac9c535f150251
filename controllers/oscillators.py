"""The oscillators the CPG integrates each tick; defined in :mod:`synergait.learning.oscillators`
(shared with the offline map training), re-exported here for the controllers' users."""

from synergait.learning.oscillators import (  # noqa: F401
    hopf_field,
    phase_of,
    point_attractor_field,
    point_attractor_solution,
    rk4_step,
    simulate,
    vdp_field,
    vdp_limit_cycle,
    vdp_period,
)

"""guardian_policy: attention-gated shared autonomy for flight.

A vision-based guardian network flies in parallel with a pilot and takes over, through a
differentiable quadratic program, when the pilot's visual attention and its own stop
matching (Yin et al., "Towards Cooperative Flight Control Using Visual-Attention").
"""

__version__ = "0.1.0"

"""The rule names of the reference model, shared by ``rules`` (``reference_scene``) and
``strategies`` (``scenes``); a module of their own so that neither imports the other for
them."""

DIVISION_RULES = ("division", "division_timer", "area_gate", "velocity_gate", "shape_gate")
# the rules of the reference model (examples/hexanematic.toml, whose integrator and
# parameter values differ: the rules' defaults are those of the previous reference, see
# docs/parameters.md)
REFERENCE_RULES = ("euler_maruyama", "velocity_damping", "propulsion", "pair_potential", "wall",
                   "motility_decay", "ou_noise", "alignment", "front_bias") + DIVISION_RULES

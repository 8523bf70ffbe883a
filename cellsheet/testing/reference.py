"""The rule names of the reference model, shared by ``rules`` (``reference_scene``) and
``strategies`` (``scenes``); a module of their own so that neither imports the other for
them."""

# the rules of examples/hexanematic.toml; their defaults are the reference values
REFERENCE_RULES = ("euler_maruyama", "velocity_damping", "propulsion", "pair_potential", "wall",
                   "motility_decay", "ou_noise", "alignment", "front_bias", "division",
                   "division_timer", "area_gate", "velocity_gate", "shape_gate")
DIVISION_RULES = ("division", "division_timer", "area_gate", "velocity_gate", "shape_gate")

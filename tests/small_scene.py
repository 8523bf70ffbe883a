"""A small scene written out in full, for tests that run ``cellsheet`` on a file: the previous
reference model (as examples/variants/expanding_gas.toml, euler_maruyama) on an 8 x 8 sheet,
4 steps. Written out so these tests do not move when the reference scene is recalibrated."""

SCENE = """\
[run]
seed = 1
dt = 0.01
steps = 4
stability_check = "off"

[initial]
kind = "hexagonal"
columns = 8
rows = 8
mean_area = 7.1
x_start = 2.0
jitter = 0.05

[boundary]
alpha_radius = 12.0
r_offset = 4.0
ghost_spacing = 2.0
wall_zone = 2.0

[output]
every = 2
checkpoint_every = 2
figure = false

[rules.euler_maruyama]

[rules.velocity_damping]
alpha1 = 1.0

[rules.propulsion]
kappa = 1.0

[rules.pair_potential]
U0 = 200.0
U1 = 1.0
r_a = 1.5

[rules.wall]
k = 100.0
x0 = 2.0

[rules.motility_decay]
alpha2 = 1.0

[rules.ou_noise]
sigma0 = 3.0
rho0 = 0.1408
tau = 1.0

[rules.alignment]
beta = 0.16

[rules.front_bias]
D = 6.0

[rules.division]

[rules.division_timer]
initial_max = 10.0
mean_cycle = 10.0

[rules.area_gate]
R_d = 5.2

[rules.velocity_gate]
v_max = 2.0

[rules.shape_gate]
R0 = 2.0
"""

"""The scene: every setting of a run, validated into frozen attrs classes."""

from __future__ import annotations

from typing import Any

import attrs

from .params import param


@attrs.frozen
class RunConfig:
    seed: int = param(1, min=0, max=2**63 - 1, doc="root of the run's SeedSequence")
    dt: float = param(0.01, unit="hr", min=0.0, strict_min=True,
                      doc="time step", source="paper: Δt = 0.01 hr")
    steps: int = param(10000, min=0, doc="number of steps", source="paper: 10⁴ steps")
    max_step_fraction: float = param(
        0.5, min=0.0, strict_min=True,
        doc="largest displacement per step allowed, as a fraction of the smallest cell's "
            "radius √(A/π); beyond it the run stops with a numerical-instability error")
    adaptive: bool = param(False, doc="instead of stopping, redo a step that moves a cell too "
                                      "far as two half steps (recursively)")
    max_halvings: int = param(6, min=0, max=30,
                              doc="adaptive: how many times a step may be halved")
    tolerance: float = param(0.0, unit="µm", min=0.0,
                             doc="adaptive steps: the local position error accepted per step "
                                 "(0 = fixed steps of run.dt); the integrator must give an error "
                                 "estimate (stochastic_heun). run.dt is then the first step and "
                                 "the clock of observers (docs/accuracy.md)")
    tolerance_velocity: float = param(0.0, unit="µm/hr", min=0.0,
                                      doc="adaptive steps: the local velocity error accepted "
                                          "per step; 0 = run.tolerance / run.dt")
    tolerance_relative: float = param(0.0, min=0.0,
                                      doc="adaptive steps: relative tolerance, on each cell's "
                                          "displacement over the step and on its speed")
    dt_min: float = param(1e-6, unit="hr", min=0.0, strict_min=True,
                          doc="adaptive steps: the smallest step; an error still above the "
                              "tolerance there stops the run with one line")
    dt_max: float = param(0.0, unit="hr", min=0.0,
                          doc="adaptive steps: the largest step (0 = no bound but the scene's "
                              "stability limit, from cellsheet check)")
    stability_check: str = param("warn", choices=("warn", "off", "error"),
                                 doc="cellsheet run: warn (one line on stderr) or stop when the "
                                     "integrator amplifies a lattice or wall mode at this dt "
                                     "(cellsheet check), or check nothing")
    threads: int = param(0, min=0,
                         doc="threads of the compiled kernels on large sheets (0 = every core); "
                             "the numbers are the same at any count")
    reuse_memory: bool = param(True,
                               doc="keep a step's large temporary arrays in the heap for the "
                                   "next step instead of fresh pages from the kernel (glibc, "
                                   "for the whole process once raised; a third of a 10⁶-cell "
                                   "step was page faults); the numbers do not change")


@attrs.frozen
class InitialConfig:
    kind: str = param("hexagonal", choices=("hexagonal", "file", "run"),
                      doc="a jittered hexagonal sheet, positions read from a file, or a frame "
                          "of an earlier run's output file")
    columns: int = param(38, min=1, doc="hexagonal: columns of cells along x")
    rows: int = param(40, min=1, doc="hexagonal: rows along y (sets the strip height)")
    mean_area: float = param(7.1, unit="µm²", min=0.0, strict_min=True,
                             doc="hexagonal: lattice cell area",
                             source="paper: ⟨Ā⟩ at t = 0 ≈ 7.1 µm²")
    x_start: float = param(2.0, unit="µm", doc="hexagonal: x of the first column, measured "
                                               "from the wall (domain.x_min)")
    jitter: float = param(0.05, min=0.0, doc="hexagonal: Gaussian jitter, in lattice spacings")
    radius: float = param(0.0, unit="µm", min=0.0,
                          doc="hexagonal, boundary.kind = 'island': the lattice is cut to the "
                              "disc of this radius about the origin (columns and rows are "
                              "unused); required for an island")
    gap_width: float = param(0.0, unit="µm", min=0.0,
                             doc="hexagonal, boundary.kind = 'wound': the cells within "
                                 "gap_width / 2 of the box's middle line x = x_min + L_x / 2 "
                                 "are cut out, a stripe across the box along y")
    gap_radius: float = param(0.0, unit="µm", min=0.0,
                              doc="hexagonal, boundary.kind = 'wound': the cells within this "
                                  "distance of the box's centre are cut out, a disc (a wound "
                                  "needs exactly one of gap_width and gap_radius)")
    file: str = param("", doc="file: path to .csv (x, y per line) or .npy (N, 2); run: a "
                               "cellsheet output file (.h5); relative to the scene file")
    frame: int | None = param(None, type=int,
                              doc="run: the frame to start from, 0 = the first, negative "
                                  "from the end; not given = -1, the last")


@attrs.frozen
class DomainConfig:
    height: float = param(0.0, unit="µm", min=0.0,
                          doc="strip height L_y (periodic in y); 0 = from the initial sheet. "
                              "Required for kind = 'file'; must stay 0 for 'hexagonal', whose "
                              "rows fix it")
    x_min: float = param(0.0, unit="µm", doc="position of the wall (of the box's left "
                                            "side for boundary.kind = 'periodic_box')")
    width: float = param(0.0, unit="µm", min=0.0,
                         doc="periodic box: its width L_x (periodic in x); 0 = from the "
                             "initial sheet. Required for kind = 'file' in a box; must stay 0 "
                             "for 'hexagonal', whose columns fix it. Unused by the strip")


@attrs.frozen
class BoundaryConfig:
    kind: str = param("strip", choices=("strip", "periodic_box", "island", "wound"),
                      doc="strip: periodic in y, a wall at domain.x_min, a free front closed "
                          "by ghosts; periodic_box: periodic in x and y, no wall, no ghosts "
                          "(the alpha-shape and ghost settings below are unused); island: a "
                          "colony in the open plane, free all around (initial.radius), no "
                          "wall, no periodicity; wound: periodic in x and y with a gap "
                          "(initial.gap_width or gap_radius) whose rims are closed by ghosts. "
                          "Island and wound: every ghost is a front ghost, rules.wall is an "
                          "error (docs/colonies.md)")
    alpha_radius: float = param(12.0, unit="µm", min=0.0, strict_min=True,
                                doc="alpha shape: Delaunay triangles with a larger "
                                    "circumradius are outside the tissue")
    r_offset: float = param(4.0, unit="µm", min=0.0, strict_min=True,
                            doc="outward offset of the alpha shape on which ghosts sit")
    ghost_spacing: float = param(2.0, unit="µm", min=0.0, strict_min=True,
                                 doc="largest spacing of ghosts along the offset curve")
    wall_zone: float = param(2.0, unit="µm", min=0.0,
                             doc="ghosts with x <= x_min + wall_zone are rear (wall) ghosts")
    triangulator: str = param("auto", choices=("auto", "triangle", "qhull"),
                              doc="Delaunay backend")
    tessellation: str = param("track", choices=("track", "insert", "rebuild"),
                              doc="track: the cells' Delaunay triangulation is kept from step "
                                  "to step (repaired by edge flips) and the ghosts are inserted "
                                  "into it; insert: the cells are triangulated afresh every "
                                  "step, the ghosts inserted; rebuild: cells and ghosts are "
                                  "triangulated from scratch. Same tessellation to round-off")


@attrs.frozen
class OutputConfig:
    path: str = param("", doc="HDF5 output file (relative to the working directory); "
                               "empty = no file unless -o is given")
    every: int = param(100, min=1, doc="store a frame every this many steps")
    figure: bool = param(True, doc="write a PNG of the final tessellation beside the output")
    vertices: bool = param(False, doc="also store every cell's Voronoi polygon per frame")
    compression: str = param("auto",
                             choices=("auto", "shuffle+gzip", "gzip", "lzf", "shuffle+lzf",
                                      "none"),
                             doc="HDF5 filter of the frames' per-cell datasets of a new file "
                                 "(gzip at level 1; shuffle: bytes regrouped first); none: "
                                 "uncompressed; auto: shuffle+gzip if the first frame has "
                                 "8192 cells or more, else none. Readers decode every one")
    checkpoint_every: int = param(1000, min=0,
                                  doc="rewrite the checkpoint in the output file every this "
                                      "many steps (0: only when interrupted)")


@attrs.frozen
class RuleConfig:
    name: str
    enabled: bool
    params: Any  # the rule's own attrs Params instance
    table: dict  # the table as resolved (defaults filled), for the output file
    provider: str = ""  # the distribution chosen when several publish the name


@attrs.frozen
class Scene:
    run: RunConfig
    initial: InitialConfig
    domain: DomainConfig
    boundary: BoundaryConfig
    output: OutputConfig
    rules: dict  # name -> RuleConfig, in the order the scene lists them
    source: str = ""  # path of the scene file, for messages
    base_dir: str = "."  # directory relative paths in the scene refer to

    def active_rules(self) -> list[RuleConfig]:
        return [r for r in self.rules.values() if r.enabled]

    def params(self, rule: str):
        return self.rules[rule].params

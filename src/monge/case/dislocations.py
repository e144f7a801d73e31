"""The case schema of the dislocations family (``problem = "dislocations"``).

Dislocation loops as clouds of monopoles (Deffo, Ariza & Ortiz, JMPS 122 (2019) 566; the solver
is :mod:`monge.solvers.dislocations`, the mathematics docs/theory.md §6).  This module validates
a case once, at the edge, and imports no solver.

Case keys (every invalid key is a CaseError naming it, exit code 2)::

    problem = "dislocations"          dim = 3 (optional)       name = "..." (optional)
    [material]   shear_modulus, poisson_ratio, core_radius, drag          (required)
                 core_energy = 0.1 (c, in mu |b|^2 per unit length)
    [[loops]]    kind = "glide" | "prismatic" | "frank-read" | "rectangle"
                 glide/prismatic: radius, center = [0, 0, 0], normal, burgers, monopoles,
                   pinned = false  (a glide loop has b in its plane, a prismatic loop b along
                   its normal; it glides on its cylinder)
                 frank-read: length, center, normal (glide plane), direction (of the source
                   segment, in the plane), burgers (in the plane), monopoles (on the source:
                   rounded up to 12 k + 1, two short pins of 1/10 of the spacing at the ends
                   and 12 k - 1 free monopoles between them, so that the nodes can be spread
                   evenly), arm_length = length: a closed rectangle whose source side glides
                   between its two pins while the other three sides (two arms along the
                   normal and the return side) are pinned; arms = "elastic" (default: the
                   closing sides are dislocations whose stress acts on the source) |
                   "inert" (they only close the current and take no part in the elastic
                   energy: the pinned segment of DD codes, pins as point obstacles)
                 rectangle: length (along direction), width, center, normal, direction (in
                   the plane), burgers (in the plane), monopoles (in all): a free glide loop
                   whose long sides are two straight dislocations of opposite sign;
                   pinned_ends = false (true: the short sides are pinned, so that the long
                   sides are two segments of opposite sign pinned at their ends, a dipole)
    [loading]    stress = [s11, s22, s33, s23, s13, s12]              (default zero)
    [crystal]    slip_systems = "none" (default) | "bcc-110" | [[normal, direction], ...]
                 screw_angle = 5 (degrees), glide = true (false: nodes move in the plane
                 normal to the line),
                 lattice_parameter (slip_systems = "bcc-110" only; default 2/sqrt(3), so that
                 1/2 <111> has length 1): every loop's Burgers vector must be a BCC lattice
                 vector (a0/2) [h, k, l], h, k, l all odd or all even
    [transport]  scheme = "line-free" (default: the seeds' method of monopoles, every
                 monopole is a node, no line order, remeshing and topology changes on the
                 measure; docs/dislocations.md "Line-free scheme") | "line-based" (each
                 line kept in order, with transport nodes placed along it),
                 reconnect = true (line-free) | false (line-based): monopoles of opposite
                 b (x) xi closer than capture_radius = 0.5 max_spacing (and than half their
                 mean length) annihilate and the lines reconnect across them (on the
                 measure, in both schemes), junctions = true (line-free: meeting
                 lines of Burgers vectors b1, b2 zip into b1 + b2 where Frank's rule
                 |b1 + b2|^2 < |b1|^2 + |b2|^2 says it lowers the energy),
                 support = 1.25 node_spacing (line-free: the nodal spacing h of the shape
                 functions on the monopoles, support radius h sqrt(-ln tol / gamma)),
                 resync = 1 (line-free only, in [0, 1]: at each remeshing every free monopole
                 moves by this fraction of the way to the positions that the line
                 elements give the monopoles: the least-squares fit, pins held, of
                 x_c - x_a = (xi_a + xi_c)/2 over every pair of neighbours along a line,
                 one sparse solve; the line elements, and so the content, are untouched;
                 1 with support = 4.5 core_radius and max_spacing = 0.48 core_radius holds
                 a pinned source in one piece through its activation, and removes the
                 drift between positions and line elements that a reconnection leaves,
                 docs/dislocations.md "Activation stress", "Emission on the line-free
                 scheme"),
                 smooth = 1 (line-free only, in [0, 1]: at each remeshing, before resync, every
                 free monopole with free neighbours ahead and behind takes smooth / 8 of
                 its length times the second difference of the unit tangents, t+ + t- -
                 2 t, and each neighbour gives half of it back: a filter of the line
                 elements' orientation, 1 - smooth sin^4(k/2) per pass for a wave of k per
                 spacing, that keeps the content exact; 1 removes the zigzag that a
                 reconnection leaves and the smooth map cannot, docs/dislocations.md
                 "Emission on the line-free scheme"),
                 shape = "lme" (line-based default) | "gaussian" (line-free default: the
                 seeds' max-ent Gaussian, defined at every monopole whatever its
                 neighbours), gamma = 1.8, tol = 1e-6,
                 h_factor = 2 (node support h = h_factor x node spacing), closure = true,
                 closure_metric = 1 (in (0, 2]: the exponent p of the closure's least-change
                 metric sum dW^2 / N^p, N the plain weights; 0.5 spreads the change over
                 each row more evenly and slows the kink on a line-free source's loop,
                 docs/dislocations.md "Emission on the line-free scheme"),
                 node_spacing = 2 core_radius (at least 12 nodes per loop; every d-th
                 monopole along each line, d near node_spacing / spacing),
                 remesh = true, max_spacing = core_radius, min_spacing = 0.3 max_spacing,
                 respace = true (re-space stretched lines along their curve instead of
                 splitting), target_spacing = 0.6 max_spacing (spacing after re-spacing),
                 collapse_radius = 2 core_radius (smaller loops are removed; a
                 case that starts with a free loop this small is refused),
                 order = 1 (conditions d/ds s^p = 0 up to p = order on the stencils),
                 max_step = 0.5 (largest displacement per step in units of max_spacing;
                 larger steps are cut into substeps, at most 10,000 a step: beyond, the run
                 stops with exit 3 naming time.dt), max_turn = 30 (largest turn of a
                 line element per step, degrees: the linear push-forward stretches what
                 it should rotate, and next to a pin the line turns about a fixed point;
                 larger steps are cut into substeps)
    [interactions] far_field = "auto" (default: the direct sum up to 3e4 monopoles, the
                 measured crossover, "harmonic" above) | "direct"
                 | "tree" (Cartesian Taylor expansions of the core kernel R_a) |
                 "harmonic" (the kernel split into 13 harmonic potentials on pairs
                 farther apart than a gap of 25 a at 1e-6, solid harmonics; the exact
                 kernel on every closer pair), tolerance = 1e-6 (rms error of the forces
                 against the direct sum, in (0, 1); it sets the tree's expansion order,
                 opening angle and, for "harmonic", the gap; timings, memory and the 1e6
                 estimate: docs/performance.md "Dislocation far field")
    [solver]     method = "L-BFGS-B" | "trust-constr", rtol = 1e-6, max_iter = 2000
    [sink]       radius, center = [0, 0, 0] (optional; no sink without it): a sphere that
                 absorbs the dislocations leaving it, a grain boundary or surface as a
                 perfect sink without image stresses: a line (cycle, or cluster of the
                 measure) without pins that lies wholly outside it is removed, its content
                 (zero to round-off for a closed loop) given to the nearest line
    [time]       end (0: compute the energy only), dt (required when end > 0)

Example:
    >>> case = parse({"problem": "dislocations",
    ...               "material": {"shear_modulus": 1.0, "poisson_ratio": 0.3,
    ...                            "core_radius": 1.0, "drag": 1.0},
    ...               "loops": [{"kind": "glide", "radius": 10.0, "normal": [0, 0, 1],
    ...                          "burgers": [1.0, 0, 0], "monopoles": 128}],
    ...               "time": {"end": 0}}, "doc")
    >>> case.material.core_energy, case.transport.node_spacing, case.time.dt is None
    (0.1, 2.0, True)
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from monge.case.common import OutputSpec, header, parse_output
from monge.case.guards import (
    GAMMA_MAX,
    check_magnitude,
    check_rounding,
    format_bytes,
    memory_limit,
)
from monge.case.table import Table
from monge.core.lines import unit
from monge.errors import CaseError
from monge.expr import brief

__all__ = [
    "KINDS",
    "METHODS",
    "FAR_FIELDS",
    "SCHEMES",
    "Crystal",
    "DislocationCase",
    "DislocationMaterial",
    "DislocationTime",
    "InteractionsSpec",
    "LoopSpec",
    "SinkSpec",
    "SolverSpec",
    "TransportSpec",
    "bcc_110_systems",
    "parse",
]

KINDS = ("glide", "prismatic", "frank-read", "rectangle")
METHODS = ("L-BFGS-B", "trust-constr")
SCHEMES = ("line-based", "line-free")
# The closing sides of a Frank-Read source: "elastic" (dislocations like any other, whose
# stress acts on the source and which feel its stress, though they never move) or "inert"
# (they only close the current, for the transport and its invariants, and take no part in
# the elastic energy: the pinned segment of the DD codes, whose pins are point obstacles)
ARMS = ("elastic", "inert")
FAR_FIELDS = ("auto", "direct", "tree", "harmonic")
BCC_LATTICE = 2.0 / math.sqrt(3.0)  # a0 for which 1/2 <111> has length 1


@dataclass(frozen=True)
class DislocationMaterial:
    """``[material]``: the isotropic elastic medium the lines live in (shear modulus, Poisson
    ratio), their core (radius a of the non-singular kernel, energy c mu |b|^2 per length) and
    their drag B (linear mobility 1/B per unit length)."""

    shear_modulus: float
    poisson_ratio: float
    core_radius: float
    drag: float
    core_energy: float = 0.1


@dataclass(frozen=True)
class LoopSpec:
    """One ``[[loops]]`` entry: a glide or prismatic circle, or a Frank-Read source."""

    kind: str
    burgers: tuple
    normal: tuple
    center: tuple
    monopoles: int
    radius: float | None = None
    length: float | None = None
    direction: tuple | None = None
    arm_length: float | None = None  # frank-read: the arms; rectangle: the width
    pinned: bool = False
    pinned_ends: bool = False  # rectangle: its short sides pinned
    arms: str = "elastic"  # frank-read: "elastic" or "inert" closing sides (ARMS)


@dataclass(frozen=True)
class Crystal:
    """``[crystal]``: slip systems for cross-slip of screw parts, and the glide constraint."""

    slip_systems: str | tuple = "none"
    systems: tuple = ()  # ((normal, direction), ...) as unit vectors
    screw_angle: float = 5.0
    glide: bool = True
    lattice_parameter: float | None = None  # bcc-110 only


@dataclass(frozen=True)
class TransportSpec:
    """``[transport]``: the line stencil, its nodes, the remeshing and the step limits."""

    shape: str = "gaussian"
    gamma: float = 1.8
    tol: float = 1e-6
    h_factor: float = 2.0
    closure: bool = True
    remesh: bool = True
    max_spacing: float = 1.0
    min_spacing: float = 0.3
    collapse_radius: float = 2.0
    node_spacing: float = 2.0
    order: int = 1
    max_step: float = 0.5
    max_turn: float = 30.0
    respace: bool = True
    target_spacing: float = 0.6
    scheme: str = "line-free"
    capture_radius: float = 0.5
    junctions: bool = True
    support: float = 2.5
    reconnect: bool = True
    resync: float = 1.0
    smooth: float = 1.0
    closure_metric: float = 1.0

    @property
    def topology_changes(self) -> bool:
        """Lines cut and reconnect on the measure (the line-free scheme, or ``reconnect``):
        the loop labels go stale, and short bridges stand across the cusps."""
        return self.scheme == "line-free" or self.reconnect


@dataclass(frozen=True)
class InteractionsSpec:
    """``[interactions]``: how the long-range pair sum is evaluated (direct or by a tree code
    beyond ~1e4 monopoles) and the relative error allowed in its far field."""

    far_field: str = "auto"
    tolerance: float = 1e-6


@dataclass(frozen=True)
class SolverSpec:
    """``[solver]``: the minimiser of one incremental step."""

    method: str = "L-BFGS-B"
    rtol: float = 1e-6
    max_iter: int = 2000


@dataclass(frozen=True)
class SinkSpec:
    """``[sink]``: a sphere that absorbs the loops that leave it (docs/dislocations.md
    "Sink")."""

    radius: float
    center: tuple = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class DislocationTime:
    """``[time]``: ``end`` (0: the energy only) and ``dt`` (required when end > 0)."""

    end: float
    dt: float | None = None


@dataclass(frozen=True)
class DislocationCase:
    """A validated ``problem = "dislocations"`` case."""

    name: str
    problem: str
    dim: int
    material: DislocationMaterial
    loops: tuple
    stress: tuple
    crystal: Crystal
    transport: TransportSpec
    solver: SolverSpec
    time: DislocationTime
    output: OutputSpec
    interactions: InteractionsSpec = InteractionsSpec()
    sink: SinkSpec | None = None
    data: dict = field(default_factory=dict, compare=False, repr=False)


def bcc_110_systems() -> tuple:
    """The 12 BCC {110}<111> slip systems as (unit normal, unit direction) pairs.

    >>> len(bcc_110_systems())
    12
    """
    normals, dirs = [], []
    for p in set(itertools.permutations((1, 1, 0))):
        for s in itertools.product((1, -1), repeat=3):
            n = tuple(a * b for a, b in zip(p, s, strict=True))
            if n not in normals and tuple(-c for c in n) not in normals:
                normals.append(n)
    for s in itertools.product((1, -1), repeat=3):
        if s not in dirs and tuple(-c for c in s) not in dirs:
            dirs.append(s)
    out = []
    for n in sorted(normals):
        for d in sorted(dirs):
            if sum(a * b for a, b in zip(n, d, strict=True)) == 0:
                out.append((tuple(unit(n)), tuple(unit(d))))
    return tuple(out)


def _nonzero(t: Table, name: str, v) -> tuple:
    if not np.linalg.norm(v) > 0:
        raise CaseError(t.k(name), "must be a non-zero vector")
    return v


def _parse_loop(t: Table) -> tuple[LoopSpec, float]:
    kind = t.choice("kind", KINDS)
    burgers = _nonzero(t, "burgers", t.vector("burgers", 3))
    normal = _nonzero(t, "normal", t.vector("normal", 3))
    center = t.vector("center", 3, [0.0, 0.0, 0.0])
    monopoles = t.number("monopoles", integer=True, ge=4 if kind == "frank-read" else 8)
    bn = float(np.dot(unit(burgers), unit(normal)))
    if kind in ("glide", "frank-read", "rectangle") and abs(bn) > 1e-9:
        raise CaseError(t.k("burgers"), f"a {kind} {'loop' if kind == 'glide' else 'source'} "
                        f"needs b in its plane, got b.n/|b| = {bn:.3g}")
    if kind == "prismatic" and abs(abs(bn) - 1.0) > 1e-9:
        raise CaseError(t.k("burgers"), "a prismatic loop needs b along its normal, got "
                        f"b.n/|b| = {bn:.3g}")
    if kind == "frank-read":
        length = t.number("length", gt=0)
        direction = _nonzero(t, "direction", t.vector("direction", 3))
        dn = float(np.dot(unit(direction), unit(normal)))
        if abs(dn) > 1e-9:
            raise CaseError(t.k("direction"), f"must lie in the glide plane, got d.n = {dn:.3g}")
        arm = t.number("arm_length", length, gt=0)
        spec = LoopSpec(kind, burgers, normal, center, monopoles, length=length,
                        direction=direction, arm_length=arm,
                        arms=t.choice("arms", ARMS, "elastic"))
        spacing = length / monopoles
    elif kind == "rectangle":
        length = t.number("length", gt=0)
        width = t.number("width", gt=0)
        direction = _nonzero(t, "direction", t.vector("direction", 3))
        dn = float(np.dot(unit(direction), unit(normal)))
        if abs(dn) > 1e-9:
            raise CaseError(t.k("direction"), f"must lie in the glide plane, got d.n = {dn:.3g}")
        spec = LoopSpec(kind, burgers, normal, center, monopoles, length=length,
                        direction=direction, arm_length=width,
                        pinned_ends=t.boolean("pinned_ends", False))
        spacing = 2 * (length + width) / monopoles
    else:
        radius = t.number("radius", gt=0)
        spec = LoopSpec(kind, burgers, normal, center, monopoles, radius=radius,
                        pinned=t.boolean("pinned", False))
        spacing = 2 * math.pi * radius / monopoles
    t.finish()
    return spec, spacing


def _parse_crystal(t: Table) -> Crystal:
    raw = t.get("slip_systems", "none")
    if isinstance(raw, str):
        if raw not in ("none", "bcc-110"):
            raise CaseError(t.k("slip_systems"), f"must be 'none', 'bcc-110' or a list of "
                            f"[normal, direction] pairs, got {brief(raw)}")
        systems = bcc_110_systems() if raw == "bcc-110" else ()
        label = raw
    elif isinstance(raw, list) and raw:
        out = []
        for i, pair in enumerate(raw):
            key = f"{t.k('slip_systems')}[{i}]"
            ok = (isinstance(pair, list) and len(pair) == 2 and all(
                isinstance(v, list) and len(v) == 3 and all(
                    isinstance(c, int | float) and not isinstance(c, bool) for c in v)
                for v in pair))
            if not ok:
                raise CaseError(key, f"expected [[n1, n2, n3], [d1, d2, d3]], got {brief(pair)}")
            n, d = (np.asarray(v, dtype=float) for v in pair)
            if not (np.linalg.norm(n) > 0 and np.linalg.norm(d) > 0):
                raise CaseError(key, "normal and direction must be non-zero")
            if abs(float(unit(n) @ unit(d))) > 1e-9:
                raise CaseError(key, "the slip direction must lie in the slip plane (n.d = 0)")
            out.append((tuple(unit(n)), tuple(unit(d))))
        systems = tuple(out)
        label = tuple(tuple(tuple(v) for v in p) for p in raw)
    else:
        raise CaseError(t.k("slip_systems"), f"must be 'none', 'bcc-110' or a non-empty list of "
                        f"[normal, direction] pairs, got {brief(raw)}")
    a0 = None
    if raw == "bcc-110":
        a0 = t.number("lattice_parameter", BCC_LATTICE, gt=0)
    elif t.has("lattice_parameter"):
        raise CaseError(t.k("lattice_parameter"), "applies to slip_systems = 'bcc-110' only")
    c = Crystal(label, systems, t.number("screw_angle", 5.0, gt=0, lt=45),
                t.boolean("glide", True), a0)
    t.finish()
    return c


def _check_lattice(loops: tuple, crystal: Crystal) -> None:
    """Every Burgers vector of a BCC crystal is a lattice vector (a0/2) [h, k, l] with h, k, l
    integers all odd or all even (the BCC lattice: the cube corners and the body centre)."""
    if crystal.lattice_parameter is None:
        return
    a0 = crystal.lattice_parameter
    for i, spec in enumerate(loops):
        hkl = 2.0 * np.asarray(spec.burgers, float) / a0
        r = np.round(hkl)
        ok = np.all(np.abs(hkl - r) <= 1e-6 * max(1.0, float(np.abs(hkl).max())))
        parity = np.mod(r, 2)
        if not (ok and np.all(parity == parity[0])):
            raise CaseError(f"loops.{i}.burgers", f"is not a lattice vector of the BCC crystal "
                            f"(crystal.lattice_parameter = {a0:.6g}): 2 b / a0 = "
                            f"{np.round(hkl, 4).tolist()}, need integers all odd or all even")



def _parse_material(t: Table) -> DislocationMaterial:
    mat = DislocationMaterial(t.number("shear_modulus", gt=0),
                              t.number("poisson_ratio", gt=-1, lt=0.5),
                              t.number("core_radius", gt=0), t.number("drag", gt=0),
                              t.number("core_energy", 0.1, ge=0))
    t.finish()
    return mat


def _parse_transport(t: Table, mat: DislocationMaterial) -> TransportSpec:
    max_sp = t.number("max_spacing", mat.core_radius, gt=0)
    scheme = t.choice("scheme", SCHEMES, "line-free")
    node_spacing = t.number("node_spacing", 2.0 * mat.core_radius, ge=0)
    support = 1.25 * node_spacing
    filters = 1.0 if scheme == "line-free" else 0.0  # resync and smooth: line-free only
    if support == 0 and not t.has("support"):  # node_spacing = 0: every monopole a node
        if scheme == "line-free":
            raise CaseError(t.k("support"), "missing: its default, 1.25 node_spacing, is 0 "
                            "with node_spacing = 0 (give the line-free map's support)")
        support = 2.5 * mat.core_radius  # unused by the line-based scheme: the default one
    tr = TransportSpec(
        shape=t.choice("shape", ("lme", "gaussian"),
                       "gaussian" if scheme == "line-free" else "lme"),
        gamma=t.number("gamma", 1.8, gt=0, le=GAMMA_MAX),
        tol=t.number("tol", 1e-6, gt=0, lt=1),
        h_factor=t.number("h_factor", 2.0, ge=1, le=3),
        closure=t.boolean("closure", True),
        remesh=t.boolean("remesh", True),
        max_spacing=max_sp,
        min_spacing=t.number("min_spacing", 0.3 * max_sp, gt=0, lt=0.5 * max_sp),
        collapse_radius=t.number("collapse_radius", 2.0 * mat.core_radius, ge=0),
        node_spacing=node_spacing,
        order=t.number("order", 1, integer=True, ge=1, le=3),
        max_step=t.number("max_step", 0.5, gt=0, le=2),
        max_turn=t.number("max_turn", 30.0, gt=0, le=90),
        respace=t.boolean("respace", True),
        target_spacing=t.number("target_spacing", 0.6 * max_sp, gt=0, le=max_sp),
        scheme=scheme,
        capture_radius=t.number("capture_radius", 0.5 * max_sp, gt=0),
        junctions=t.boolean("junctions", True),
        reconnect=t.boolean("reconnect", scheme == "line-free"),
        support=t.number("support", support, gt=0),
        resync=t.number("resync", filters, ge=0, le=1),
        smooth=t.number("smooth", filters, ge=0, le=1),
        closure_metric=t.number("closure_metric", 1.0, gt=0, le=2),
    )
    for key in ("resync", "smooth"):
        if getattr(tr, key) > 0 and scheme != "line-free":
            raise CaseError(t.k(key), "is for transport.scheme = \"line-free\" (the "
                            "line-based scheme re-spaces its lines along their curve)")
    t.finish()
    return tr


def _parse_loops(raw, tr: TransportSpec) -> tuple[tuple, list[float]]:
    """The ``[[loops]]`` entries, each resolved at no more than ``transport.max_spacing``, and
    their monopole spacings."""
    if not isinstance(raw, list) or not raw:
        raise CaseError("loops", "expected one or more [[loops]] tables")
    loops, spacings = [], []
    for i, entry in enumerate(raw):
        spec, spacing = _parse_loop(Table(entry, f"loops.{i}"))
        check_magnitude(f"loops.{i}", spec.center, spec.radius, spec.length, spec.arm_length)
        if spacing > tr.max_spacing * (1 + 1e-12):
            need = math.ceil(spacing / tr.max_spacing * spec.monopoles)
            raise CaseError(f"loops.{i}.monopoles", f"spacing {spacing:.4g} exceeds "
                            f"transport.max_spacing = {tr.max_spacing:.4g}; use at least "
                            f"{need if need < 10**12 else format(need, '.3g')}")
        loops.append(spec)
        spacings.append(spacing)
    return tuple(loops), spacings


def _check_collapse(loops: tuple, tr: TransportSpec) -> None:
    """A free loop shorter than 2 pi ``transport.collapse_radius`` is removed by the first
    remeshing (the line-based ``remesh`` and the line-free ``remove_collapsed`` alike): a case
    that starts with one is refused, naming its size."""
    if not tr.remesh:
        return
    for i, spec in enumerate(loops):
        if spec.kind in ("glide", "prismatic") and not spec.pinned:
            key, total = "radius", 2 * math.pi * spec.radius
            what = f"a loop of radius {spec.radius:g} is smaller than"
        elif spec.kind == "rectangle" and not spec.pinned_ends:
            key, total = "length", 2 * (spec.length + spec.arm_length)
            what = f"a loop of perimeter {total:g} is shorter than 2 pi x"
        else:
            continue
        if total < 2 * math.pi * tr.collapse_radius:
            raise CaseError(f"loops.{i}.{key}", f"{what} transport.collapse_radius = "
                            f"{tr.collapse_radius:g}: the first remeshing removes it (take a "
                            "larger loop or a smaller collapse_radius)")


def _parse_loading(t: Table) -> tuple:
    stress = t.vector("stress", 6, [0.0] * 6)
    t.finish()
    return stress


def _parse_solver(t: Table) -> SolverSpec:
    solver = SolverSpec(t.choice("method", METHODS, "L-BFGS-B"),
                        t.number("rtol", 1e-6, gt=0, lt=1),
                        t.number("max_iter", 2000, integer=True, ge=1))
    t.finish()
    return solver


def _parse_interactions(t: Table) -> InteractionsSpec:
    spec = InteractionsSpec(t.choice("far_field", FAR_FIELDS, "auto"),
                            t.number("tolerance", 1e-6, gt=0, lt=1))
    t.finish()
    return spec


def _parse_sink(raw, loops: tuple) -> SinkSpec | None:
    if raw is None:
        return None
    t = Table(raw, "sink")
    radius = t.number("radius", gt=0)
    center = t.vector("center", 3, [0.0, 0.0, 0.0])
    t.finish()
    check_magnitude("sink", center, radius)
    for i, spec in enumerate(loops):
        # a loop's reach about its centre: a circle's radius, a rectangle's diagonal (a bound
        # on its half diagonal): what starts wholly outside would be absorbed at the first step
        reach = (spec.radius if spec.radius is not None
                 else math.hypot(spec.length, spec.arm_length))
        gap = float(np.linalg.norm(np.subtract(spec.center, center))) - reach
        if gap > radius and not spec.pinned and spec.kind != "frank-read":
            raise CaseError("sink.radius", f"{radius:g} leaves loops.{i} wholly outside the "
                            f"sink (its nearest point is {gap:.4g} from sink.center): it would "
                            "be absorbed at the first step")
    return SinkSpec(radius, center)


def _parse_time(t: Table) -> DislocationTime:
    end = t.number("end", ge=0)
    dt = t.number("dt", None, gt=0)
    if end > 0 and dt is None:
        raise CaseError("time.dt", "missing required key (needed when time.end > 0)")
    time = DislocationTime(end, dt)
    t.finish()
    return time


# A lower bound on the bytes a monopole costs: its position, Burgers vector, line element,
# normal and velocity (15 doubles) and its share of the line stencil and the minimiser's
# vectors; a case is refused only when even this does not fit.
BYTES_PER_MONOPOLE = 200


def _check_memory(loops: tuple | list) -> None:
    """Refuse, before any work, monopoles that cannot fit in the machine's memory."""
    limit = memory_limit()
    total = sum(spec.monopoles for spec in loops)
    need = float(total) * BYTES_PER_MONOPOLE
    if limit is not None and need > limit:
        i = max(range(len(loops)), key=lambda k: loops[k].monopoles)
        raise CaseError(f"loops.{i}.monopoles", f"{total:.3g} monopoles need at least "
                        f"{format_bytes(need)} of memory; this machine has "
                        f"{format_bytes(limit)}")


def parse(data: dict, stem: str) -> DislocationCase:
    """Validate a ``problem = "dislocations"`` case (keys in the module docstring)."""
    data = dict(data)
    top, name, problem, dim = header({**data, "dim": data.get("dim", 3)}, stem, dims=(3,))
    mat = _parse_material(Table(top.get("material", None), "material"))
    tr = _parse_transport(Table(top.get("transport", None), "transport", required=False), mat)
    loops, spacings = _parse_loops(top.get("loops", None), tr)
    _check_memory(loops)
    for i, (spec, spacing) in enumerate(zip(loops, spacings, strict=True)):
        # after the memory: a count too large is named as such
        reach = spec.radius if spec.radius is not None else spec.length + spec.arm_length
        check_rounding(f"loops.{i}.center", max(map(abs, spec.center)) + reach, spacing,
                       "the monopole spacing")
    stress = _parse_loading(Table(top.get("loading", None), "loading", required=False))
    crystal = _parse_crystal(Table(top.get("crystal", None), "crystal", required=False))
    _check_lattice(loops, crystal)
    interactions = _parse_interactions(Table(top.get("interactions", None), "interactions",
                                             required=False))
    solver = _parse_solver(Table(top.get("solver", None), "solver", required=False))
    time = _parse_time(Table(top.get("time", None), "time"))
    sink = _parse_sink(top.get("sink", None), loops)
    if time.end > 0:  # end = 0 computes the energy only: nothing is remeshed
        _check_collapse(loops, tr)
    output = parse_output(top)
    top.finish()
    return DislocationCase(name, problem, dim, mat, loops, stress, crystal, tr, solver, time,
                           output, interactions, sink, data)

r"""Dislocations against closed-form and quadrature references (docs/theory.md §8.9).

- the exact non-singular energy of a circular loop, by quadrature of the double line integral
  reduced to 1-D angle integrals (:func:`loop_energy_quadrature`), its asymptotic closed form
  for R >> a (:func:`loop_energy_closed_form`; Hirth & Lothe, *Theory of Dislocations*, 2nd ed.
  1982, ch. 6, with cut-off a) and the radial self-force -dE/dR / (2 pi R)
  (:func:`loop_self_force_reference`);
- the non-singular stresses of infinite straight screw and edge dislocations (Cai, Arsenlis,
  Weinberger & Bulatov, JMPS 54 (2006) 561; :func:`straight_screw_stress`,
  :func:`straight_edge_stress`);
- the line-tension estimate of the activation stress of a Frank-Read source (Hirth & Lothe
  ch. 8, plus the line tension of the core energy; :func:`frank_read_activation_stress`), and
  the criterion that decides a source's dynamic activation from its apex, the same on both
  transport schemes (:class:`SourceActivation`).

They are independent of the monopole sum: the tests and ``examples/prismatic_loop_energy.toml``
compare the solver's energies, stresses and motions with them.  A dislocation case sets no
``[reference]``, so :func:`metrics` raises and :func:`errors` is empty (nothing is added to
``summary.json``).

Example
-------
>>> from monge.core.lines import circular_loop
>>> from monge.solvers.dislocations.elasticity import energy
>>> x, b, xi = circular_loop([0, 0, 0], [0, 0, 1], 20.0, [0, 0, 1.0], 256)
>>> e = energy(x, b, xi, mu=1.0, nu=0.3, a=1.0)
>>> ref = loop_energy_quadrature(20.0, [0, 0, 1.0], [0, 0, 1], mu=1.0, nu=0.3, a=1.0)
>>> bool(abs(e / ref - 1) < 1e-3)
True
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.integrate import quad

from monge.core.lines import cycles, line_order, unit
from monge.solvers.dislocations.elasticity import ElasticParams
from monge.verification.base import no_errors, no_reference

__all__ = [
    "SOURCE_LENGTH",
    "SOURCE_MATERIAL",
    "SourceActivation",
    "content_roundoff",
    "errors",
    "frank_read_activation_stress",
    "frank_read_source_case",
    "loop_energy_closed_form",
    "loop_energy_quadrature",
    "loop_self_force_reference",
    "metrics",
    "source_apex",
    "source_sagitta",
    "straight_edge_stress",
    "straight_screw_stress",
]

# No case of this family names a reference yet (verification.base).
metrics = no_reference
errors = no_errors


def gamma_n(n: int) -> float:
    """gamma_n = n u / (1 - n u), u the unit round-off: the worst-case relative error of a sum
    of n terms in floating point, whatever their order (Higham, Accuracy and Stability of
    Numerical Algorithms, 2nd ed., §4.2).

    >>> 1.1e-13 < gamma_n(1000) < 1.2e-13  # about 1000 u, u = 2^-53
    True
    """
    u = float(np.finfo(float).eps) / 2
    return n * u / (1 - n * u)


def content_roundoff(b: np.ndarray, xi: np.ndarray) -> float:
    """The worst-case round-off of the Burgers content sum_a b_a (x) xi_a of n monopoles,
    gamma_n sum_a |b_a| |xi_a|, gamma_n = n u / (1 - n u) (Higham, Accuracy and Stability of
    Numerical Algorithms, 2nd ed., §4.2), whatever the order of the sum (BLAS kernel, SIMD
    width, FMA): the bound an exactly conserved content is held to.

    >>> content_roundoff(np.ones((3, 3)), np.ones((3, 3))) < 1e-14
    True
    """
    return gamma_n(len(xi)) * float(np.sum(np.linalg.norm(b, axis=1)
                                           * np.linalg.norm(xi, axis=1)))






def source_sagitta(x, xi, b, line, pinned, pins) -> float:
    """How far a Frank-Read source has bowed out: the largest distance of the free monopoles
    of its line (the recovered cycles that hold a pinned monopole) from the chord through its
    two pins ``pins`` (2, 3); 0 where no such line is found.  An emission shows as a drop of
    the sagitta from several L to below L at the step where the loop pinches off.

    >>> from monge.core.lines import straight_chain
    >>> x, b, xi = straight_chain([0, 0, 0], [0, 1.0, 0], 4.0, [0, 1.0, 0], 8)
    >>> source_sagitta(x, xi, b, np.zeros(8, int), np.zeros(8, bool), [[0, -2, 0], [0, 2, 0]])
    0.0
    """
    pins = np.asarray(pins, float)
    found, _ = cycles(line_order(x, xi, b, line, pinned))
    held = [c for c in found if pinned[c].any() and (~pinned[c]).any()]
    if not held:
        return 0.0
    free = np.concatenate([c[~pinned[c]] for c in held])
    return _from_chord(x[free], pins)


def _from_chord(points, pins) -> float:
    """The largest distance of ``points`` from the line through the two ``pins``."""
    d = unit(pins[1] - pins[0])
    r = points - pins[0]
    return float(np.linalg.norm(r - np.outer(r @ d, d), axis=1).max())


def cluster_sagitta(x, b, pinned, pins, reach: float) -> float:
    """:func:`source_sagitta` on the measure alone, for the line-free scheme (no line order):
    the largest distance from the chord through ``pins`` of the free monopoles in the clusters
    of the measure (:func:`monge.solvers.dislocations.measure.clusters`, monopoles of one
    Burgers vector within ``reach`` of each other) that hold a pinned monopole; 0 where none
    holds a free one.

    >>> from monge.core.lines import straight_chain
    >>> x, b, xi = straight_chain([0, 0, 0], [0, 1.0, 0], 4.0, [0, 1.0, 0], 8)
    >>> x[3, 0] = 0.25
    >>> cluster_sagitta(x, b, np.arange(8) % 7 == 0, [[0, -2, 0], [0, 2, 0]], 1.0)
    0.25
    """
    from monge.solvers.dislocations.measure import clusters

    pins = np.asarray(pins, float)
    pinned = np.asarray(pinned, bool)
    lab = clusters(x, b, reach)
    free = np.isin(lab, np.unique(lab[pinned])) & ~pinned
    if not free.any():
        return 0.0
    return _from_chord(x[free], pins)


def glide_loop_speed(radius: float, material, burgers, normal, tau: float) -> float:
    """Normal speed of a circular glide loop of ``radius`` under the resolved shear ``tau``
    (outwards positive), with linear drag: (tau |b| + f_self(R)) / B, f_self the elastic
    self-force per length (:func:`loop_self_force_reference`) less the core line energy's
    core_energy mu b^2 / R (``material``: a case's dislocation material).  The reference that
    an emitted loop's mean normal velocity dA/dt / length is checked against."""
    b = float(np.linalg.norm(burgers))
    mu = material.shear_modulus
    f = (loop_self_force_reference(radius, burgers, normal, mu, material.poisson_ratio,
                                   material.core_radius)
         - material.core_energy * mu * b * b / radius)
    return (tau * b + f) / material.drag


def _loop_split(burgers, normal) -> tuple[float, float]:
    nrm = unit(normal, "normal")
    bv = np.asarray(burgers, dtype=np.float64).reshape(3)
    bn = float(bv @ nrm)
    bg = float(np.linalg.norm(bv - bn * nrm))
    return bn, bg


def _loop_integrals(radius: float, a: float) -> tuple[float, float, float]:
    """The three 1-D integrals over the angle phi between two points of the circle.

    With R_a(phi)^2 = 2 R^2 (1 - cos phi) + a^2:
      Jp = ∫ [cos phi / R_a + R^2 (1 - cos phi)^2 / R_a^3] dphi   (e_r . H . e_r')
      J1 = ∫ cos phi / R_a dphi,   J3 = ∫ a^2 cos phi / R_a^3 dphi  (lap R_a = 2/R_a + a^2/R_a^3)
    over [0, 2 pi] (twice [0, pi]); the integrands peak in phi < a/R, hence the break points.
    """
    R = float(radius)
    a2 = float(a) ** 2

    # 1 - cos(phi) = 2 sin^2(phi/2): no cancellation for phi ~ a/R << 1
    def om(p):
        sh = math.sin(0.5 * p)
        return 2.0 * sh * sh

    def ra(p):
        return math.sqrt(2.0 * R * R * om(p) + a2)

    def fp(p):
        rr = ra(p)
        o = om(p)
        return (1.0 - o) / rr + R * R * o * o / rr**3

    def f1(p):
        return (1.0 - om(p)) / ra(p)

    def f3(p):
        return a2 * (1.0 - om(p)) / ra(p) ** 3

    pts = [k * math.sqrt(a2) / R for k in (0.5, 2.0, 8.0, 32.0) if k * math.sqrt(a2) / R < 3.0]
    out = []
    for f in (fp, f1, f3):
        val, _ = quad(f, 0.0, math.pi, points=pts or None, limit=400, epsabs=0.0, epsrel=1e-12)
        out.append(2.0 * val)
    return out[0], out[1], out[2]


def loop_energy_quadrature(radius: float, burgers, normal, mu: float, nu: float, a: float) -> float:
    """Exact non-singular energy of a circular loop (continuous double line integral).

    Rotational symmetry reduces the double integral (6.5) of docs/theory.md §6.5 to 1-D
    integrals over the angle between the two points.  Split b = b_n n + b_g (normal and
    in-plane parts); the cross terms vanish (b x t of the normal part is radial, of the
    in-plane part normal, and H has no radial-normal component for r in the plane),
    so E = E_p(b_n) + E_g(|b_g|) with
      E_p = pi R^2 b_n^2 c2 Jp,
      E_g = (pi R^2 b_g^2 / 2) [c1 (2 J1 + J3) + c2 J1]   (∫ sin th sin(th-phi) dth = pi cos phi)
    and c1 = mu/(8 pi), c2 = mu/(4 pi (1-nu)).

    >>> e = loop_energy_quadrature(1000.0, [0, 0, 1.0], [0, 0, 1], 1.0, 0.3, 1.0)
    >>> c = loop_energy_closed_form(1000.0, [0, 0, 1.0], [0, 0, 1], 1.0, 0.3, 1.0)
    >>> bool(abs(e / c - 1) < 1e-6)
    True
    """
    p = ElasticParams(mu, nu, a)
    if not radius > 0:
        raise ValueError("radius must be positive")
    bn, bg = _loop_split(burgers, normal)
    jp, j1, j3 = _loop_integrals(radius, a)
    R2 = float(radius) ** 2
    ep = math.pi * R2 * bn * bn * p.c2 * jp
    eg = 0.5 * math.pi * R2 * bg * bg * (p.c1 * (2.0 * j1 + j3) + p.c2 * j1)
    return ep + eg


def loop_energy_closed_form(
    radius: float, burgers, normal, mu: float, nu: float, a: float
) -> float:
    """Asymptotic (R >> a) non-singular energy of a circular loop, error O((a/R)^2 ln(R/a)).

    Prismatic part (b_n):  mu b_n^2 R / (2 (1-nu)) [ln(8R/a) - 1]      (Cai et al. 2006, as
                           quoted in issue 4; same as Hirth & Lothe ch. 6 with rho = a)
    Glide part (b_g):      (2-nu) mu b_g^2 R / (4 (1-nu)) [ln(8R/a) - 2] + mu b_g^2 R / 8
    The leading terms are Hirth & Lothe's singular loop energies with cut-off a; the constants
    follow from J1 = (2/R)(ln(8R/a) - 2), J3 = 2/R and Jp = (2/R)(ln(8R/a) - 1) + O(a^2/R^3)
    (K(k) ~ ln(4/k') for the complete elliptic integral in J1); the extra mu b_g^2 R / 8 of the
    glide loop is the a^2/R_a^3 part of lap R_a, absent from the prismatic loop.

    >>> round(loop_energy_closed_form(100.0, [0, 0, 1.0], [0, 0, 1], 1.0, 0.0, 1.0), 6)
    284.230586
    """
    ElasticParams(mu, nu, a)
    bn, bg = _loop_split(burgers, normal)
    R = float(radius)
    lg = math.log(8.0 * R / a)
    ep = mu * bn * bn * R / (2.0 * (1.0 - nu)) * (lg - 1.0)
    eg = (2.0 - nu) * mu * bg * bg * R / (4.0 * (1.0 - nu)) * (lg - 2.0) + mu * bg * bg * R / 8.0
    return ep + eg


def loop_self_force_reference(
    radius: float, burgers, normal, mu: float, nu: float, a: float
) -> float:
    """Radial self-force per unit length of a circular loop, -dE/dR / (2 pi R), exact.

    dE/dR of :func:`loop_energy_quadrature` by a 5-point central difference (step 1e-3 R; the
    truncation error is O(1e-12) relative, the quadrature noise O(1e-9)).  Negative: a loop
    left to itself shrinks.

    >>> f = loop_self_force_reference(50.0, [0, 0, 1.0], [0, 0, 1], 1.0, 0.3, 1.0)
    >>> bool(f < 0)
    True
    """
    h = 1e-3 * float(radius)

    def e(r):
        return loop_energy_quadrature(r, burgers, normal, mu, nu, a)

    d = (e(radius - 2 * h) - 8 * e(radius - h) + 8 * e(radius + h) - e(radius + 2 * h)) / (12 * h)
    return -d / (2.0 * math.pi * float(radius))


def straight_screw_stress(points, b: float, mu: float, a: float) -> np.ndarray:
    """Non-singular stress of an infinite screw dislocation along +z through the origin.

    b . xi > 0 (b = b e_z).  Cai et al. (2006), straight dislocations with rho_a^2 = x^2+y^2+a^2:
      sigma_xz = -mu b/(2 pi) y/rho_a^2 (1 + a^2/rho_a^2),
      sigma_yz =  mu b/(2 pi) x/rho_a^2 (1 + a^2/rho_a^2),
    all other components zero; a -> 0 gives sigma_thz = mu b/(2 pi r) (Hirth & Lothe ch. 3).

    >>> round(float(straight_screw_stress([[1.0, 0, 0]], 1.0, 1.0, 1e-9)[0, 1, 2] * 2 * np.pi), 9)
    1.0
    """
    p = np.atleast_2d(np.asarray(points, dtype=np.float64))
    x, y = p[:, 0], p[:, 1]
    r2 = x * x + y * y + a * a
    f = mu * b / (2.0 * np.pi) / r2 * (1.0 + a * a / r2)
    s = np.zeros((p.shape[0], 3, 3))
    s[:, 0, 2] = s[:, 2, 0] = -f * y
    s[:, 1, 2] = s[:, 2, 1] = f * x
    return s


def straight_edge_stress(points, b: float, mu: float, nu: float, a: float) -> np.ndarray:
    """Non-singular stress of an infinite edge dislocation along +z, b = b e_x, glide plane y = 0.

    Cai et al. (2006), with D = mu b / (2 pi (1-nu)) and rho_a^2 = x^2 + y^2 + a^2:
      sigma_xx = -D y/rho_a^2 [1 + 2 (x^2 + a^2)/rho_a^2]
      sigma_yy =  D y/rho_a^2 [1 - 2 (y^2 + a^2)/rho_a^2]
      sigma_xy =  D x/rho_a^2 [1 - 2 y^2/rho_a^2]
      sigma_zz = -2 nu D y/rho_a^2 [1 + a^2/rho_a^2]  (= nu (sigma_xx + sigma_yy))
    a -> 0 gives the Volterra fields of Hirth & Lothe ch. 3 (extra half plane in y > 0).

    >>> s = straight_edge_stress([[0, 1.0, 0]], 1.0, 1.0, 0.0, 1e-9)[0]
    >>> round(float(s[0, 0] * 2 * np.pi), 9), round(float(s[1, 1] * 2 * np.pi), 9)
    (-1.0, -1.0)
    """
    p = np.atleast_2d(np.asarray(points, dtype=np.float64))
    x, y = p[:, 0], p[:, 1]
    r2 = x * x + y * y + a * a
    D = mu * b / (2.0 * np.pi * (1.0 - nu))
    s = np.zeros((p.shape[0], 3, 3))
    s[:, 0, 0] = -D * y / r2 * (1.0 + 2.0 * (x * x + a * a) / r2)
    s[:, 1, 1] = D * y / r2 * (1.0 - 2.0 * (y * y + a * a) / r2)
    s[:, 2, 2] = -2.0 * nu * D * y / r2 * (1.0 + a * a / r2)
    s[:, 0, 1] = s[:, 1, 0] = D * x / r2 * (1.0 - 2.0 * y * y / r2)
    return s




def frank_read_activation_stress(length: float, mu: float, nu: float, a: float, b: float,
                                 core: float = 0.0, cos2: float = 1.0) -> float:
    """Line-tension estimate of the activation stress of a Frank-Read source of length L.

    Hirth & Lothe, *Theory of Dislocations* (2nd ed. 1982) ch. 8: the segment bowed to the
    critical semicircle r = L/2,
      tau = mu b / (2 pi (1-nu) L) {[1 - (nu/2)(3 - 4 cos^2 beta)] ln(L/a) - 1 + nu/2},
    plus the line tension 2 c mu b / L of the core energy c mu b^2 per length
    (``core`` = c, ``material.core_energy``).  ``cos2`` = cos^2 beta, beta the angle between b
    and the segment (1: a screw source).  docs/theory.md §8.9.

    >>> round(frank_read_activation_stress(60.0, 1.0, 0.3, 1.0, 1.0, core=0.1), 4)
    0.018
    """
    return mu * b / (2 * math.pi * (1 - nu) * length) * (
        (1 - nu / 2 * (3 - 4 * cos2)) * math.log(length / a) - 1 + nu / 2) \
        + 2 * core * mu * b / length


SOURCE_LENGTH = 40.0  # a: the source of docs/dislocations.md "Frank-Read source"
SOURCE_MATERIAL = {"shear_modulus": 1.0, "poisson_ratio": 0.3, "core_radius": 1.0, "drag": 1.0,
                   "core_energy": 0.1}


def frank_read_source_case(factor: float, scheme: str = "line-based", monopoles: int = 53,
                           transport: dict | None = None,
                           length: float = SOURCE_LENGTH) -> tuple[dict, float]:
    """(case, tau): the Frank-Read source of docs/dislocations.md "Frank-Read source" under
    tau = ``factor`` x tau_HL, as a case table for :func:`monge.case.load_case`.

    A screw segment of ``length`` (b = e_y along it, mu = b = a = 1, nu = 0.3, drag 1) between
    pins at (0, -+length/2, 0) on the glide plane z = 0, its default arms along +z, loaded by
    sigma_23 = -tau (the resolved shear on z = 0 along b); tau_HL is
    :func:`frank_read_activation_stress` with the material's core energy (0.1 mu b^2, the
    default, written into the case so that the two cannot differ).  ``transport``
    adds keys to ``[transport]`` (``scheme`` and ``max_step`` = 1 a are set); the output is off.
    The benchmark of the activation stress and the tests of both schemes run this one case.

    >>> case, tau = frank_read_source_case(1.4, "line-free")
    >>> case["transport"]["scheme"], round(tau, 4)  # tau_HL = 0.0243 mu b / a at L = 40 a
    ('line-free', 0.034)
    """
    m = SOURCE_MATERIAL
    tau = factor * frank_read_activation_stress(length, m["shear_modulus"], m["poisson_ratio"],
                                                m["core_radius"], 1.0, m["core_energy"], 1.0)
    case = {"problem": "dislocations", "material": dict(m),
            "loops": [{"kind": "frank-read", "length": length, "normal": [0, 0, 1.0],
                       "direction": [0, 1.0, 0], "burgers": [0, 1.0, 0],
                       "monopoles": monopoles}],
            "loading": {"stress": [0, 0, 0, -tau, 0, 0]},
            "transport": {"scheme": scheme, "max_step": 1.0, **(transport or {})},
            "time": {"end": 1e9, "dt": 1.0}, "output": {"vtk": False, "plot": False}}
    return case, tau


def source_apex(x, velocity, pinned, pins) -> tuple[float, float]:
    """(h, v): the sagitta of a pinned source's apex, the free monopole farthest from the
    segment between its two pins ``pins`` = (p0, p1), and that monopole's glide speed."""
    p0, p1 = (np.asarray(p, float) for p in pins)
    seg = p1 - p0
    free = np.flatnonzero(~np.asarray(pinned, bool))
    d = np.asarray(x, float)[free] - p0
    s = np.clip(d @ seg / (seg @ seg), 0.0, 1.0)
    dist = np.linalg.norm(d - s[:, None] * seg, axis=1)
    k = int(np.argmax(dist))
    return float(dist[k]), float(np.linalg.norm(np.asarray(velocity)[free[k]]))


class SourceActivation:
    """Whether a pinned source under a constant stress is *activated*, comes to *rest*, or
    runs away, decided from its apex step by step (the same rule on both transport schemes:
    docs/dislocations.md "Activation stress against the line-based scheme").

    ``free_speed`` is M tau b, the speed of a free straight dislocation under the stress.

    - *activated*: h >= ACTIVE_H L (past the critical semicircle r = L/2 and beyond the largest
      stable sagitta of an arc through the pins) and the apex speed rising;
    - *at rest*: h < REST_H L, the apex speed v and dh/dt below ``rest_fraction`` M tau b, v
      falling at each of the last SMOOTH_STEPS steps by less than half each time (a line
      relaxing to an equilibrium decays smoothly: its slowest mode relaxes over
      ~ B L^2 / (pi^2 T), many steps; an apex that stops within a step or two is held by
      something else), and the sagitta it would reach decaying on at its present rate,
      h + v / lambda, still short of REST_H L.  Just above the threshold the apex passes its
      bottleneck at about M b (tau - tau_c) (measured 1.5e-3 M tau b at 1.08 tau_HL on the
      line-based scheme), so an "at rest" can be wrong only within ~ rest_fraction tau of it;
    - *runaway*: the apex faster than RUNAWAY M tau b.  The apex of a line bowing out between
      its pins is slower than a free straight dislocation (its own convex line and the pinned
      sides hold it back), so this is a numerical instability, not an activation.

    >>> w = SourceActivation(((0, -20, 0), (0, 20, 0)), free_speed=1.0)
    >>> pinned, v = np.array([True, False, True]), np.zeros((3, 3))
    >>> for h, speed in ((20.0, 0.4), (30.0, 0.5)):  # past 0.6 L = 24 and faster
    ...     v[1, 0] = speed
    ...     verdict = w.observe(np.array([[0, -20, 0], [h, 0, 0], [0, 20, 0]]), v, pinned, 1.0)
    >>> verdict
    'activated'
    """

    ACTIVE_H = 0.6
    REST_H = 0.5
    RUNAWAY = 1.5
    SMOOTH_STEPS = 5

    def __init__(self, pins, free_speed: float, rest_fraction: float = 1e-3):
        self.pins = pins
        self.length = float(np.linalg.norm(np.subtract(pins[1], pins[0], dtype=float)))
        self.free_speed = float(free_speed)
        self.rest_fraction = float(rest_fraction)
        self.h = 0.0
        self.v = self.v_prev = math.inf
        self.rate = 0.0
        self.ratios: list[float] = []
        self.v_min, self.h_at_min = math.inf, math.nan
        self.h_end = math.nan
        self.verdict: str | None = None

    def observe(self, x, velocity, pinned, dt: float) -> str | None:
        """Take the state after a step of ``dt``; return the verdict once decided, else None."""
        h, v = source_apex(x, velocity, pinned, self.pins)
        self.rate, self.h, self.v_prev, self.v = (h - self.h) / dt, h, self.v, v
        self.ratios = (self.ratios + [v / self.v_prev])[-self.SMOOTH_STEPS:]
        if v < self.v_min:
            self.v_min, self.h_at_min = v, h
        length, ref = self.length, self.free_speed
        if v > self.RUNAWAY * ref:
            self.verdict = "runaway"
        elif h >= self.ACTIVE_H * length and v > self.v_prev:
            self.verdict = "activated"
        elif (h < self.REST_H * length and max(v, self.rate) < self.rest_fraction * ref
              and len(self.ratios) == self.SMOOTH_STEPS
              and all(0.5 < q < 1.0 for q in self.ratios)):
            lam = math.log(self.v_prev / v) / dt
            self.h_end = h + v / lam
            if self.h_end < self.REST_H * length:
                self.verdict = "at rest"
        return self.verdict


class EmissionWatch:
    """A Frank-Read source's emissions and its emitted loops' speed, step by step (the
    repeated-emission tests of both transport schemes: docs/dislocations.md "Repeated
    emission", "Emission on the line-free scheme").

    An emission is the step where the source's sagitta h (:func:`source_sagitta`, or
    :func:`cluster_sagitta` on the measure) drops from beyond 2 L to below L: the loop has
    pinched off and the source re-formed between its pins.  At each of ``ages`` after an
    emission and again ``span`` later, ``loop()`` gives the emitted loop's slipped area A and
    length l (None where there is none: that probe gives no ratio); their mean normal
    velocity dA/dt / l over the span is divided by ``reference(R)`` (:func:`glide_loop_speed`)
    at the radius R of the mean area: one ratio per age in ``ratios`` as (R, ratio).

    >>> w = EmissionWatch(20.0, lambda R: 1.0, ages=(10.0,), span=2.0)
    >>> area = lambda t: math.pi * (50.0 + (t - 60.0)) ** 2  # a circle growing at speed 1
    >>> for t, h in ((40.0, 50.0), (50.0, 5.0), (60.0, 8.0), (62.0, 9.0)):
    ...     R = 50.0 + (t - 60.0)
    ...     w.observe(t, h, lambda: (area(t), 2 * math.pi * R))
    >>> w.emissions, [round(r, 12) for _, r in w.ratios]
    ([50.0], [1.0])
    """

    def __init__(self, length: float, reference, ages=(600.0, 900.0), span: float = 40.0):
        self.length = float(length)
        self.reference = reference
        self.ages = tuple(float(a) for a in ages)
        self.span = float(span)
        self.emissions: list[float] = []
        self.ratios: list[tuple[float, float]] = []
        self._h = 0.0
        self._probe: tuple[float, tuple[float, float]] | None = None

    def observe(self, t: float, sagitta: float, loop) -> None:
        """Take the time and the source's sagitta after a step; ``loop`` is called (for
        (area, length) of the emitted loop) only at the probe times."""
        if self._h > 2 * self.length and sagitta < self.length:
            self.emissions.append(float(t))
        self._h = sagitta
        age = t - self.emissions[-1] if self.emissions else -1.0
        if self._probe is None and any(abs(age - a) < 1e-9 for a in self.ages):
            start = loop()
            self._probe = None if start is None else (float(t), start)
        elif self._probe is not None and abs(t - self._probe[0] - self.span) < 1e-9:
            (a0, l0), end = self._probe[1], loop()
            self._probe = None
            if end is None:  # the loop has gone (absorbed): no ratio, which the tests count
                return
            a1, l1 = end
            R = math.sqrt(0.5 * (a0 + a1) / math.pi)
            v = (a1 - a0) / self.span / (0.5 * (l0 + l1))
            self.ratios.append((R, v / self.reference(R)))


def step_invariants_hold(diagnostics: dict, step: int, b, xi) -> bool:
    """The invariants of a dislocation run after ``step`` steps: the Burgers content within the
    gamma_n bound per step (:func:`content_roundoff`), the weak closedness at round-off and no
    content removed (debris gives its content to a line)."""
    d = diagnostics
    return (d["burgers_content_drift"] <= (step + 1) * content_roundoff(b, xi)
            and d["closedness_residual"] < 1e-12 and d["removed_content"] == 0.0)


def follow_emission(model, st, end: float, dt: float, watch: EmissionWatch, sagitta, loop,
                    on_step=None):
    """Step a Frank-Read source to ``end`` with fixed ``dt``, feeding ``watch`` the sagitta
    ``sagitta(st)`` and, at its probe times, ``loop(st)`` = (area, length) of the emitted loop;
    ``on_step(st, diagnostics)`` sees every step.  Returns (state, last diagnostics, the steps
    that broke :func:`step_invariants_hold` as (t, drift, closedness, removed content))."""
    import monge.solvers.dislocations as dd

    broken, d = [], {}
    while st.t < end - 1e-9:
        st = dd.step(model, st, dt)
        d = dd.diagnostics(model, st)
        if not step_invariants_hold(d, st.step, st.b, st.xi):
            broken.append((st.t, d["burgers_content_drift"], d["closedness_residual"],
                           d["removed_content"]))
        if on_step is not None:
            on_step(st, d)
        watch.observe(st.t, sagitta(st), functools.partial(loop, st))
    return st, d, broken

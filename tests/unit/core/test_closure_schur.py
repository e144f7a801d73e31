"""The closure's least-change systems solved by eliminating each stencil row's own conditions
first (``closure._SchurSolve``, taken above ``closure.SCHUR_FROM`` non-zeros): the same least
change as one LU of the whole system, to the systems' conditioning.  The stencils of the unit
tests are below the threshold, so it is lowered here."""

import numpy as np
import pytest

import monge.core.lines.closure as closure


def _systems(monkeypatch):
    """The two least-change systems of a line-free glide loop's closure (R = 12 a, spacing
    0.32 a, support 6 a: the keys of the line-free emission example)."""
    import monge.solvers.dislocations as dd
    from monge.case import load_case

    case = {"problem": "dislocations",
            "material": {"shear_modulus": 1.0, "poisson_ratio": 0.3, "core_radius": 1.0,
                         "drag": 1.0},
            "loops": [{"kind": "glide", "radius": 12.0, "normal": [0, 0, 1.0],
                       "burgers": [1.0, 0, 0], "monopoles": 236}],
            "transport": {"scheme": "line-free", "max_spacing": 0.48, "min_spacing": 0.16,
                          "target_spacing": 0.32, "support": 6.0, "closure_metric": 0.25},
            "time": {"end": 0}, "output": {"vtk": False, "plot": False}}
    seen = []
    plain = closure.least_change

    def spy(C, r, W0, omega, polish=False, local=None):
        seen.append((C, r, W0, omega, polish, local))
        return plain(C, r, W0, omega, polish, local)

    monkeypatch.setattr(closure, "least_change", spy)
    dd.init(load_case(case))
    monkeypatch.setattr(closure, "least_change", plain)
    return seen


def test_the_schur_solve_is_the_least_change_of_one_lu(monkeypatch):
    """Both systems (rows and columns; the zero sums alone) give the same corrected weights
    to 1e-12 of the largest (the regularisation of the singular system is 1e-12 of its
    equilibrated diagonal), and each meets its conditions as well as one LU does, to
    round-off."""
    systems = _systems(monkeypatch)
    assert len(systems) == 2 and all(s[5] is not None for s in systems)
    for C, r, W0, omega, polish, local in systems:
        monkeypatch.setattr(closure, "SCHUR_FROM", 0)
        W_s, viol_s = closure.least_change(C, r, W0, omega, polish, local)
        monkeypatch.setattr(closure, "SCHUR_FROM", np.inf)
        W_lu, viol_lu = closure.least_change(C, r, W0, omega, polish, local)
        scale = float(np.abs(W_lu).max())
        assert np.abs(W_s - W_lu).max() <= 1e-12 * scale
        eps = np.finfo(float).eps
        assert viol_s <= max(4 * viol_lu, 64 * eps * max(float(np.abs(r).max()), 1.0))


def test_rows_without_conditions_of_their_own_fall_back_to_one_lu(monkeypatch):
    """With no row-local conditions marked, least_change factorises the whole system."""
    C, r, W0, omega, polish, local = _systems(monkeypatch)[1]
    monkeypatch.setattr(closure, "SCHUR_FROM", 0)
    W_none, _ = closure.least_change(C, r, W0, omega, polish, np.full(C.shape[0], -1))
    W_lu, _ = closure.least_change(C, r, W0, omega, polish, None)
    np.testing.assert_array_equal(W_none, W_lu)


@pytest.mark.parametrize("m", [0, 3])
def test_row_sums_is_np_add_at_bit_for_bit(m):
    rng = np.random.default_rng(m)
    rows = rng.integers(0, max(m, 1), 50 if m else 0)
    v = rng.standard_normal((rows.size, 2, 3))
    ref = np.zeros((m, 2, 3))
    np.add.at(ref, rows, v)
    np.testing.assert_array_equal(closure.row_sums(rows, v, m), ref)

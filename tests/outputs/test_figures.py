"""The figures (vs_mujoco.outputs.figures), read back from their artists."""

import numpy as np
import pytest
from brute_force import wilson_bounds

from vs_mujoco.outputs.figures import SAME_PATH_M, path_3d_figure, success_figure


def _summary(family, kind, seed, n, successes):
    """A sweep summary of n scenes with the given successes per strategy, its intervals the
    Wilson bounds written out."""
    return {"family": family, "kind": kind, "seed": seed, "n": n,
            "runs": {k: {"success_rate": s / n, "success_interval_95": list(wilson_bounds(s, n))}
                     for k, s in successes.items()}}


def test_success_bars_are_the_rates_with_their_intervals(tmp_path, saved_figures):
    """Two families, three strategies and a user's one in the second only: one bar per
    (family, strategy) present, its height 100 x the rate, its error bar the interval, the
    bars of a family grouped around its tick; the strategies named as the figures name
    them."""
    sums = [_summary("fov", "spheres", 100, 10, {"planned": 9, "baseline": 4, "straight": 0}),
            _summary("rotation", "circles", 200, 4, {"planned": 4, "baseline": 1,
                                                     "straight": 2, "mine:Line": 3})]
    png = success_figure(sums, tmp_path / "s.png")
    assert png.is_file()
    (ax,) = saved_figures["s.png"].axes
    bars = {c.get_label(): c for c in ax.containers if hasattr(c, "patches")}
    assert set(bars) == {"planned", "classical IBVS", "straight path", "mine:Line"}
    names = {"planned": "planned", "classical IBVS": "baseline", "straight path": "straight",
             "mine:Line": "mine:Line"}
    seen = 0
    for label, c in bars.items():
        key = names[label]
        groups = [i for i, s in enumerate(sums) if key in s["runs"]]
        assert len(c.patches) == len(groups)
        (coll,) = c.errorbar.lines[2]
        for bar, seg, i in zip(c.patches, coll.get_segments(), groups, strict=True):
            r = sums[i]["runs"][key]
            assert bar.get_height() == pytest.approx(100 * r["success_rate"])
            assert abs(bar.get_x() + bar.get_width() / 2 - i) < 0.4  # around its tick
            np.testing.assert_allclose(np.sort(seg[:, 1]),
                                       100 * np.array(r["success_interval_95"]), atol=1e-9)
            seen += 1
    assert seen == 7
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    assert ticks[0].startswith("fov spheres") and "seeds 100-109" in ticks[0]
    assert ticks[1].startswith("rotation circles") and "seeds 200-203" in ticks[1]


def _line(x):
    """(N, 4, 4) poses whose centres run along x from 0 to ``x`` [m] at height 0.3 m."""
    P = np.tile(np.eye(4), (11, 1, 1))
    P[:, 0, 3] = np.linspace(0.0, x, 11)
    P[:, 2, 3] = 0.3
    return P


@pytest.mark.parametrize("offset, same", [(0.0, True), (0.5 * SAME_PATH_M, True),
                                          (0.01, False)])
def test_a_path_drawn_under_another_is_labelled_the_same_path(tmp_path, saved_figures,
                                                               offset, same):
    """Each path is one 3-D line through its centres; a second path that coincides with the
    camera path (it would hide it) says so in the legend, one 1 cm away does not."""
    P, Q = _line(0.2), _line(0.2)
    Q[:, 1, 3] += offset
    path_3d_figure(P, [], "t", tmp_path / "p.png", label="planned", others={"straight": Q})
    ax = saved_figures["p.png"].axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    other = "straight (the same path)" if same else "straight"
    assert set(lines) >= {"planned", other}
    for lab, ref in (("planned", P), (other, Q)):
        x, y, z = lines[lab].get_data_3d()
        np.testing.assert_allclose(np.c_[x, y, z], ref[:, :3, 3])

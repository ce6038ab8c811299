"""The same seed draws the same episodes: sweep and data-set generator against committed values.

Discrete draws (kinds, direction and point classes, counts) must match exactly; the floats come out of
sin/cos/sqrt, whose last bit differs between CPUs (numpy dispatches float64 transcendentals to SVML on
AVX-512 machines), so they are compared to a relative 1e-12: a changed draw moves them by far more.
Regenerate the fixture after a deliberate change of the draws:
``python src/btc_evaluation/test/test_episode_draws.py --write``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

FIXTURE = Path(__file__).resolve().parent / "data" / "episode_draws.json"
N_EPISODES = 20
RTOL, ATOL = 1e-12, 1e-15


def values(x, exclude: tuple[str, ...] = ()):
    """A dataclass / array / tuple tree as JSON-able lists: floats stay floats, the rest as repr."""
    if dataclasses.is_dataclass(x):
        return {f.name: values(getattr(x, f.name), exclude) for f in dataclasses.fields(x) if f.name not in exclude}
    if isinstance(x, np.ndarray):
        return [values(v, exclude) for v in x.tolist()]
    if isinstance(x, (tuple, list)):
        return [values(v, exclude) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x)
    return repr(x)


def mismatches(got, want, where: str = "") -> list[str]:
    """Every place where ``got`` differs from ``want``: exactly for non-floats, to RTOL/ATOL for floats."""
    if isinstance(want, dict):
        if not isinstance(got, dict) or got.keys() != want.keys():
            return [f"{where}: keys {sorted(got) if isinstance(got, dict) else got!r} != {sorted(want)}"]
        return [m for k in want for m in mismatches(got[k], want[k], f"{where}.{k}")]
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{where}: {got!r} != {want!r}"]
        return [m for i, (g, w) in enumerate(zip(got, want, strict=True)) for m in mismatches(g, w, f"{where}[{i}]")]
    if isinstance(want, float):
        ok = isinstance(got, float) and math.isclose(got, want, rel_tol=RTOL, abs_tol=ATOL)
        return [] if ok else [f"{where}: {got!r} != {want!r}"]
    return [] if got == want else [f"{where}: {got!r} != {want!r}"]


def draws() -> dict:
    """The episodes the committed fixture holds, drawn by today's code."""
    from btc_common.vehicle import load_vehicle_params
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation import sweep
    from btc_evaluation.generate_dataset import sample_episode
    from btc_evaluation.params import load_generator_params

    vp = load_vehicle_params()
    sp = dataclasses.replace(sweep.load_sweep_params(), sensor_noise=True)
    gp, plant = load_generator_params(), Plant(vp)
    return {
        "sweep": [values(sweep.make_episode(sp, vp, i)) for i in range(N_EPISODES)],
        # The generator's sensor noise is drawn after every other draw: the rest of each episode stays put.
        "generator": [values(sample_episode(gp, vp, 1000, i, plant), exclude=("noise",)) for i in range(N_EPISODES)],
    }


def test_sweep_and_generator_episodes_keep_their_draws():
    want = json.loads(FIXTURE.read_text())
    got = draws()
    for source in ("sweep", "generator"):
        bad = mismatches(got[source], want[source], source)
        assert not bad, f"{len(bad)} values moved, first: " + "; ".join(bad[:5])


def test_the_comparison_sees_one_changed_draw():
    want = json.loads(FIXTURE.read_text())
    got = json.loads(json.dumps(want))
    got["sweep"][3]["impulse_start_s"] *= 1 + 1e-9  # a different draw moves a value by far more than 1e-12
    got["generator"][0]["impulse_direction"] = "'above'"
    assert [m.split(":")[0] for m in mismatches(got["sweep"], want["sweep"], "sweep")] == ["sweep[3].impulse_start_s"]
    assert len(mismatches(got["generator"], want["generator"])) == 1


def test_sweep_design_hash_is_a_function_of_the_parameters():
    # The hash is over the parsed YAML (exact by construction), so it is pinned exactly.
    from btc_evaluation import sweep

    sp = sweep.load_sweep_params()
    assert sp.design_hash() == "d44e976d21cdd68e"
    assert dataclasses.replace(sp, sensor_noise=True).design_hash() == "a6b65bd7cf69f56e"
    assert dataclasses.replace(sp, reversal_dead_time_s=0.05).design_hash() != sp.design_hash()
    assert dataclasses.replace(sp, gusts=True).design_hash() != "190e303daed31599"  # the design before gust heights


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: test_episode_draws.py --write   (rewrites data/episode_draws.json from today's code)")
    FIXTURE.write_text(json.dumps(draws(), indent=1) + "\n")
    print(f"wrote {FIXTURE}")

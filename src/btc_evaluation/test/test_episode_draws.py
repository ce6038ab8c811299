"""The same seed draws the same episodes: sweep and data-set generator against committed values.

Both hit models of the impacts section: version 1 on the design of its time (its values are frozen) and
version 2 on today's defaults. Discrete draws (kinds, classes, counts) must match exactly; the floats come
out of sin/cos/sqrt, whose last bit differs between CPUs (numpy dispatches float64 transcendentals to SVML
on AVX-512 machines), so they are compared to a relative 1e-12: a changed draw moves them by far more.
After a deliberate change of the version-2 draws: ``python src/btc_evaluation/test/test_episode_draws.py
--write`` (rewrites the version-2 part only).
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
# The version-1 sweep values were drawn by these axes of the safety_sweep section.
V1_SWEEP = dict(magnitudes_n=(0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 150.0),
                point_fractions=(0.0, 0.25, 0.5, 0.75, 1.0), directions=("below", "oblique", "lateral"),
                durations_s=(0.05, 0.15), start_times_s=(1.5, 2.0), hover_altitudes_m=(1.0, 2.0, 3.0), replicates=1)
V1_ONLY_FIELDS = ("point_class",)  # sweep episode labels added with version 2 (no draws)
SOURCES = {"sweep": 1, "generator": 1, "sweep_v2": 2, "generator_v2": 2}  # fixture key -> impacts version


def version_1(params, **values):
    """``params`` (sweep or generator) with the impacts section's hit model version 1 and ``values``."""
    return dataclasses.replace(params, impacts=dataclasses.replace(params.impacts, version=1), **values)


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
    """The episodes the committed fixture holds, drawn by today's code (version 1 pinned for its keys)."""
    from btc_common.vehicle import load_vehicle_params
    from btc_dynamics_sim.plant import Plant
    from btc_evaluation import sweep
    from btc_evaluation.generate_dataset import sample_episode
    from btc_evaluation.params import load_generator_params

    vp = load_vehicle_params()
    sp = dataclasses.replace(sweep.load_sweep_params(), sensor_noise=True)
    gp, plant = load_generator_params(), Plant(vp)
    sp1, gp1 = version_1(sp, **V1_SWEEP), version_1(gp)
    return {
        "sweep": [values(sweep.make_episode(sp1, vp, i), exclude=V1_ONLY_FIELDS) for i in range(N_EPISODES)],
        # The generator's sensor noise is drawn after every other draw: the rest of each episode stays put.
        "generator": [values(sample_episode(gp1, vp, 1000, i, plant), exclude=("noise",))
                      for i in range(N_EPISODES)],
        "sweep_v2": [values(sweep.make_episode(sp, vp, i)) for i in range(N_EPISODES)],
        "generator_v2": [values(sample_episode(gp, vp, 1000, i, plant), exclude=("noise",))
                         for i in range(N_EPISODES)],
    }


def test_sweep_and_generator_episodes_keep_their_draws():
    from btc_evaluation.params import load_generator_params, load_sweep_params

    assert load_sweep_params().impacts.version == load_generator_params().impacts.version == 2  # the *_v2 keys
    want = json.loads(FIXTURE.read_text())
    got = draws()
    for source in SOURCES:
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
    # The hash is over the parsed YAML (exact by construction), so it is pinned exactly: a version-1 design
    # hashes as it did before the version existed (its sweep directories still resume).
    from btc_evaluation import sweep

    sp = version_1(sweep.load_sweep_params(), **V1_SWEEP)
    assert sp.design_hash() == "d44e976d21cdd68e"
    assert dataclasses.replace(sp, sensor_noise=True).design_hash() == "a6b65bd7cf69f56e"
    assert dataclasses.replace(sp, reversal_dead_time_s=0.05).design_hash() != sp.design_hash()
    assert dataclasses.replace(sp, gusts=True).design_hash() != "190e303daed31599"  # the design before gust heights
    # Version 2 never resumes into a version-1 directory, not even on axes both versions accept.
    both = dataclasses.replace(sweep.load_sweep_params(), directions=("below", "lateral"), point_fractions=(0.0, 1.0))
    assert both.impacts.version == 2 and version_1(both).design_hash() != both.design_hash()
    assert sweep.load_sweep_params().design_hash() != sp.design_hash()
    # Only the knobs of the design's own version are hashed.
    def impacts(p, **knobs):
        return dataclasses.replace(p, impacts=dataclasses.replace(p.impacts, **knobs)).design_hash()

    one = version_1(both)
    assert impacts(one, centre_radius_m=0.05) == one.design_hash() != impacts(one, below_cone_rad=0.3)
    assert impacts(both, below_cone_rad=0.3) == both.design_hash() != impacts(both, tip_radius_fraction=(0.5, 1.0))


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: test_episode_draws.py --write   (rewrites the version-2 part of data/episode_draws.json)")
    fixture, new = json.loads(FIXTURE.read_text()), draws()
    fixture.update({k: new[k] for k, version in SOURCES.items() if version == 2})  # version 1 stays frozen
    FIXTURE.write_text(json.dumps(fixture, indent=1) + "\n")
    print(f"wrote the version-2 episodes of {FIXTURE}")

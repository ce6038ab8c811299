"""Leave one class out: train the flip decision without a direction or point class, test it on that class (CLI).

    leave_one_out --data data/frontend/decision_v3 --hold-out direction=above --out out/loo/above

Steps: the decision data set without the held-out class (impulse-free episodes stay), the 2-output model
trained on it (train_decision), its margin / floor / hold chosen on that set's validation split, or with
--validation-data on every episode of a validation design of its own without the class, as the shipped thresholds
(decision_threshold; with --free-data also under the impulse-free flip budget), then
the safety sweep restricted to the held-out class (every variant and the bound) with that model and those
thresholds: hits of a kind the decision never saw.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from .decision_threshold import THRESHOLD_KEYS

# Held-out class -> (data set metadata field, safety_sweep arguments restricting the sweep to it).
POINT_FRACTIONS = {"centre": "0", "arm": "0.33 0.67", "hub": "1.0", "tip": "1.1 1.2"}


def held_out_episodes(eps, kind: str, name: str) -> np.ndarray:
    """Indices of the episodes of class ``name`` (kind 'direction' or 'point')."""
    field = {"direction": "impulse_direction", "point": "impulse_point_kind"}[kind]
    return np.flatnonzero(eps.meta[field] == name)


def without_class(eps, kind: str, name: str):
    """The episode set without the episodes of class ``name`` (impulse-free episodes stay)."""
    return eps.subset(np.setdiff1d(np.arange(eps.n_episodes), held_out_episodes(eps, kind, name)))


def sweep_restriction(kind: str, name: str) -> list[str]:
    """safety_sweep arguments that keep only hits of the held-out class (and no impulse-free control group)."""
    if kind == "direction":
        return ["--directions", name, "--magnitudes", "20 40 60 80 100 120 150"]
    return ["--points", POINT_FRACTIONS[name], "--magnitudes", "20 40 60 80 100 120 150"]


def controller_config_with(choice: dict, out: Path) -> Path:
    """The package's btc_controller.yaml with the supervisor's THRESHOLD_KEYS set to ``choice``."""
    from btc_controller.params import default_config_path

    doc = yaml.safe_load(Path(default_config_path()).read_text())
    sup = doc["controller_node"]["ros__parameters"]["supervisor"]
    for key in THRESHOLD_KEYS:
        sup[key] = float(choice[key])
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="leave_one_out", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="decision data set (generate_decision_dataset --out)")
    ap.add_argument("--hold-out", required=True, help="direction=CLASS or point=CLASS (e.g. direction=above)")
    ap.add_argument("--out", required=True, help="folder for the data subset, model, thresholds and sweep")
    ap.add_argument("--max-epochs", type=int, default=None, help="training epochs (default: the package YAML)")
    ap.add_argument("--episodes", type=int, default=None, help="sweep only the first N episodes of its design")
    ap.add_argument("--workers", type=int, default=None, help="sweep processes (default: all cores)")
    ap.add_argument("--free-data", help="impulse-free flights that bound the thresholds' flips, as for the shipped "
                                        "thresholds (decision_threshold --free-data; e.g. data/frontend/free_val)")
    ap.add_argument("--validation-data",
                    help="choose the thresholds on this decision data set without the held-out class (every episode: "
                         "decision_threshold --split all), e.g. data/frontend/decision_val2; default: --data's "
                         "validation split")
    ap.add_argument("--controllers", nargs="+", default=None, metavar="NAME",
                    help="sweep only these variants (default: the sweep's, every variant; e.g. btc_decision when the "
                         "others' rows of the same class and episodes are already at hand)")
    ap.add_argument("--reuse-model", action="store_true",
                    help="keep <out>/model.pt from an earlier run of the same hold-out instead of training again")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    kind, _, name = args.hold_out.partition("=")
    if kind not in ("direction", "point") or not name:
        raise SystemExit(f"--hold-out must be direction=CLASS or point=CLASS, got '{args.hold_out}'")
    if kind == "point" and name not in POINT_FRACTIONS:
        raise SystemExit(f"unknown point class '{name}' (known: {', '.join(POINT_FRACTIONS)})")
    from btc_frontend.dataset import load_episodes, save_episodes
    from btc_frontend.params import load_train_params
    from btc_frontend.train_decision import train_decision

    from . import decision_threshold

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    eps = load_episodes(args.data)
    held = held_out_episodes(eps, kind, name)
    if held.size == 0:
        raise SystemExit(f"{args.data}: no episode of {kind} class '{name}'")
    train = without_class(eps, kind, name)
    data = out / "train_data.npz"
    save_episodes(data, train)
    print(f"{args.hold_out}: {held.size} of {eps.n_episodes} episodes held out, training on {train.n_episodes}",
          flush=True)
    model = out / "model.pt"
    p = dataclasses.replace(load_train_params(), outputs=2)
    if args.max_epochs:
        p = dataclasses.replace(p, max_epochs=args.max_epochs)
    if args.reuse_model and model.is_file():
        print(f"reusing {model} (--reuse-model)", flush=True)
    else:
        info = train_decision(data, model, p, quiet=True, command=f"leave_one_out --hold-out {args.hold_out}")
        (out / "train.json").write_text(json.dumps(info, indent=1, default=float))
    free = ["--free-data", args.free_data] if args.free_data else []
    choose_on, split = data, "val"
    if args.validation_data:
        choose_on, split = out / "validation_data.npz", "all"
        val = load_episodes(args.validation_data)
        val_kept = without_class(val, kind, name)
        save_episodes(choose_on, val_kept)
        print(f"thresholds chosen on {val_kept.n_episodes} of {val.n_episodes} episodes of {args.validation_data} "
              f"(without {args.hold_out})", flush=True)
    decision_threshold.main(["--data", str(choose_on), "--model", str(model), "--split", split, *free,
                             "--json", str(out / "threshold_val.json")])
    choice = json.loads((out / "threshold_val.json").read_text())["choice"]
    cfg = controller_config_with(choice, out / "btc_controller.yaml")
    cmd = [sys.executable, "-m", "btc_evaluation.sweep", "--out", str(out / "sweep"), "--gusts", "--sensor-noise",
           "--decision-model", str(model), "--controller-config", str(cfg), *sweep_restriction(kind, name)]
    cmd += ["--episodes", str(args.episodes)] if args.episodes else []
    cmd += ["--workers", str(args.workers)] if args.workers else []
    cmd += ["--controllers", *args.controllers] if args.controllers else []
    print(" ".join(cmd), flush=True)
    return subprocess.call(cmd)


if __name__ == "__main__":
    sys.exit(main())

"""The safety sweep as a package (no rclpy): Monte Carlo survival of BTC against the baselines.

The command line is ``safety_sweep`` (:mod:`.cli`, also ``python -m btc_evaluation.sweep``); the
names below are the programmatic API (benches, tests, notebooks).
"""

from ..params import SweepParams, load_sweep_params
from .chunk import REFERENCE, run_chunk
from .design import TICK_S, Episode, design_index, episode_noise, make_episode
from .episode import COLUMNS, episode_row, flight_spec, run_episode
from .report import report
from .risk import load_learned, oracle_risk, resolve_model_path
from .run import run_sweep
from .store import CONFIG, RESULTS, read_results

__all__ = ["COLUMNS", "CONFIG", "REFERENCE", "RESULTS", "TICK_S", "Episode", "SweepParams",
           "design_index", "episode_noise", "episode_row", "flight_spec", "load_learned", "load_sweep_params",
           "make_episode", "oracle_risk", "read_results", "report", "resolve_model_path", "run_chunk", "run_episode",
           "run_sweep"]

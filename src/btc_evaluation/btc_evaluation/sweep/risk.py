"""Risk sources: what each controller variant's supervisor is fed at every tick (no rclpy).

Each variant's ``risk_source`` (btc_controller.baselines.VARIANTS) maps to one closed-loop risk source, so the
runner does not branch on the variant and a flight can be branched: zero -> ConstantRisk(0), oracle ->
RiskSchedule(oracle_risk), learned / decision -> btc_frontend.window.LearnedRiskSource (tick k's row after the
tick, read at tick k+1, as the graph runs it), none / ignored -> NoRisk. The oracle's risk is 0 until the
counterfactual oracle tick and 1 from it on (docs/design.md, "Counterfactual truth"); the sweep takes
btc_oracle's row from the counterfactual's own flight, which this source reproduces bit for bit.
"""

from __future__ import annotations

from pathlib import Path


def oracle_risk(t_s: float, flip_s: float | None) -> float:
    """1 from the counterfactual oracle's flip time ``flip_s`` on (None: never flip)."""
    if flip_s is None:
        return 0.0
    return 1.0 if t_s >= flip_s - 1e-9 else 0.0


def risk_source(name: str, sp, ep, learned, flip_s: float | None = None):
    """The risk source (btc_dynamics_sim.closed_loop.RiskSource) of controller variant ``name`` on ``ep``;
    ``learned`` is the episode's btc_frontend.window.LearnedRiskSource (btc_learned, btc_decision: each its
    model), ``flip_s`` the counterfactual oracle's flip time (btc_oracle only; None: never flip)."""
    from btc_controller.baselines import RISK_DECISION, RISK_LEARNED, RISK_ORACLE, RISK_ZERO, VARIANTS
    from btc_dynamics_sim.closed_loop import ConstantRisk, NoRisk, RiskSchedule

    source = VARIANTS[name].risk_source
    if source == RISK_ZERO:
        return ConstantRisk(0.0)
    if source == RISK_ORACLE:
        return RiskSchedule(lambda t: oracle_risk(t, flip_s))
    if source in (RISK_LEARNED, RISK_DECISION):
        if learned is None:
            raise ValueError(f"controller {name} needs the learned frontend")
        return learned
    return NoRisk()  # RISK_NONE (rule trigger) and RISK_IGNORED (no supervisor)


SHIPPED_MODEL = "gru_attention.pt"  # 1-output: P(roll-over), the paper's decision
SHIPPED_DECISION_MODEL = "gru_decision.pt"  # 2-output: P(LOC | no flip), P(LOC | flip now)


def resolve_model_path(path: str, shipped: str = SHIPPED_MODEL) -> Path:
    """'' -> the shipped model ``shipped`` (installed share dir, else the source tree of btc_frontend)."""
    if path:
        return Path(path)
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("btc_frontend")) / "models" / shipped
        if p.is_file():
            return p
    except Exception:  # not installed: fall back to the source tree
        pass
    import btc_frontend

    return Path(btc_frontend.__file__).resolve().parents[1] / "models" / shipped


def load_learned(model_path: str, shipped: str = SHIPPED_MODEL) -> tuple:
    """(predictor, window_steps, stride) of the frontend model file: LearnedRiskSource(*load_learned(path))."""
    from btc_frontend.fast import FastRiskPredictor
    from btc_frontend.model_file import load_model_file

    loaded = load_model_file(resolve_model_path(model_path, shipped))
    return (FastRiskPredictor(loaded, threads=1), loaded.config.window_steps, loaded.config.stride)

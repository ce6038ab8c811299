"""Typed parameters of btc_bringup's nodes and tools (config/btc_bringup.yaml)."""

from __future__ import annotations

from btc_common.param_spec import DIMENSIONLESS, param, params_dataclass, rule

# The YAML's empty value is a placeholder every run overrides; the node checks it (check_rule).
MUST_BE_SET = rule("must be set (the YAML holds an empty placeholder: no default)")

PACKAGE = "btc_bringup"
REPLAY_MODES = ("timed", "lockstep")


@params_dataclass
class RecorderParams:
    """Settings of the recorder (topics -> rosbag2 MCAP bag)."""

    output_dir: str = param("bag directory to create (must not exist yet)", rule=MUST_BE_SET)
    topics: tuple[str, ...] = param("topics to record, relative to the recorder's namespace or absolute", min_len=1,
                                    topic=True)


@params_dataclass
class ReplayParams:
    """Settings of replay (bag -> topics, timed or in lockstep with the node under test)."""

    bag: str = param("bag directory to replay", rule=MUST_BE_SET)
    topics: tuple[str, ...] = param("topics to publish (others in the bag are ignored)", min_len=1, topic=True)
    mode: str = param("timed: recorded spacing / rate; lockstep: each step waits for the gate answer",
                      choices=REPLAY_MODES)
    rate: float = param("timed mode: bag seconds per wall second", DIMENSIONLESS, gt=0)
    step_topic: str = param("lockstep: each message here waits for its answer", topic=True)
    gate_topic: str = param("lockstep: the answer topic (header.stamp == step stamp)", topic=True)
    gate_type: str = param("message type of gate_topic, e.g. btc_msgs/msg/MotorCommands", min_len=1)
    gate_timeout_s: float = param("lockstep: wall time to wait for an answer before going on", "s", gt=0)
    wait_for_subscribers: tuple[str, ...] = param("do not start before these topics have min_subscribers subscribers",
                                                  topic=True)
    min_subscribers: int = param("subscribers each wait_for_subscribers topic needs (2 for odom into risk and "
                                 "controller)", DIMENSIONLESS, ge=1)
    start_delay_s: float = param("wall time after the subscribers appeared before the first message", "s", ge=0)
    linger_s: float = param("wall time to stay up after the last message", "s", ge=0)
    clock_pacing_s: float = param("lockstep: wall time after each /clock message before the next message", "s", ge=0,
                                  lt=1)

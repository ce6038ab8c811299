"""ROS 2 shell helpers shared by every BTC node: parameters, QoS, time and the main() boilerplate.

A node declares the keys of its package YAML, with the ``--params-file`` / ``-p`` overrides merged in (an unknown
key is an error), each with a read-only descriptor from the core dataclass's field metadata; ``with_vehicle`` adds
``vehicle.*`` from vehicle.yaml, and any other node given ``vehicle.*`` validates them too. Invalid parameters,
including what rcl itself parses before any node code runs, exit with status 2 and one line naming the key or
file (:func:`run_node`). :func:`run_node` spins the executor named by the node's ``executor`` shell parameter
(``single`` | ``events``). See docs/parameters.md and docs/running.md, "Executors and the one-process graph".
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time
from array import array
from collections.abc import Callable, Mapping
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .node_executors import EXECUTOR_PARAMETER, EXECUTORS, FALLBACK_EXECUTOR, make_executor, node_executor_kind, spin
from .param_spec import param, parameter_specs, params_dataclass, rule
from .parameter_descriptors import describe
from .params_file_check import check_ros_parameter_override, check_ros_params_file
from .params_io import (
    ParameterError,
    dataclass_from_dict,
    dataclass_to_dict,
    flatten,
    node_section,
    package_config_path,
    read_params_file,
    unflatten,
)
from .realtime import MAX_FIFO_PRIORITY, RealtimeRequest, apply_realtime, parse_cpu_list
from .vehicle import VehicleParams, vehicle_config_path, vehicle_from_section

# Parameters every rclpy node has or that ROS tooling adds; never "unknown".
_BUILTIN_PARAMETERS = {"use_sim_time", "start_type_description_service"}
EXIT_BAD_PARAMETERS = 2
# The package YAML's section of a node's shell parameters (ShellParams): "/**/<node>", which rcl applies to the
# node in any namespace and the core's loaders (node_section: "/**", "<node>", "/<node>") never read.
SHELL_SECTION_PREFIX = "/**/"


@params_dataclass
class ShellParams:
    """Parameters of the ROS shell that node_common itself reads (declared by load_node_parameters when the
    package YAML has them, beside the node's own schema)."""

    executor: str = param("rclpy executor run_node spins: single (SingleThreadedExecutor) or events "
                          "(rclpy.experimental.EventsExecutor, a spin_once loop); read at start-up",
                          choices=EXECUTORS)
    lock_memory: bool = param("mlockall(current + future) before spinning: no page of the process is reclaimed "
                              "and re-faulted in flight (needs CAP_IPC_LOCK or ulimit -l; else one warning)")
    realtime_priority: int = param("SCHED_FIFO priority of the process before spinning, 0 = the default scheduler "
                                   "(needs CAP_SYS_NICE or an rtprio limit; else one warning)", "1", ge=0,
                                   le=MAX_FIFO_PRIORITY)
    cpu_affinity: str = param("CPUs the process runs on, taskset -c's list form ('2', '0,2-3'); '' = any",
                              rule=rule("a CPU list like '0,2-3'", lambda p, v: parse_cpu_list(v) is not None))

    def realtime(self) -> RealtimeRequest:
        return RealtimeRequest(self.lock_memory, self.realtime_priority, parse_cpu_list(self.cpu_affinity))


def _plain(value: Any) -> Any:
    if isinstance(value, (array, tuple)):
        return list(value)
    return value


def load_node_parameters(node: Node, package: str, node_key: str | None = None, with_vehicle: bool = False,
                         schema: type | Mapping[str, type] | None = None) -> dict[str, Any]:
    """Declare this node's parameters from the package YAML and return their merged nested values.

    ``node_key`` selects the node section of the YAML (default: the node's name); the ``/**``
    section is merged in as ROS does. ``with_vehicle``: also declare the airframe as ``vehicle.*`` from
    btc_common's vehicle.yaml (the one source of the airframe), described by VehicleParams. ``schema``:
    the node's parameter dataclass, or ``{block: dataclass}`` with ``""`` for the top-level keys (e.g.
    ``{"": ControllerParams, "node": ControllerNodeParams}``). With a schema the merged values (YAML
    defaults + overrides) are validated first, then every parameter is declared with the validated value
    and a ParameterDescriptor from the field metadata (btc_common.parameter_descriptors: description
    with unit, constraints, range, read-only). Without a schema the keys are declared as given (no
    validation, no description; every BTC node passes one). The YAML's ``/**/<node_key>`` section holds
    the node's shell parameters (:class:`ShellParams`: ``executor``), declared beside the node's own and
    left out of the returned values. Overrides that name no YAML key and invalid values raise
    :class:`ParameterError` naming the dotted key.
    """
    node_key = node_key or node.get_name()
    sections = read_params_file(package_config_path(package))
    section = node_section(sections, node_key)
    shell_section = f"{SHELL_SECTION_PREFIX}{node_key}"
    shell_defaults = flatten(sections.get(shell_section, {}))
    if not with_vehicle and any(name.split(".", 1)[0] == "vehicle" for name in node._parameters):
        with_vehicle = True  # given an airframe it does not use: still a valid one (VehicleParams), declared
    if with_vehicle:
        section = {**node_section(read_params_file(vehicle_config_path()), node_key), **section}
    defaults = flatten(section)
    for name in sorted(node._parameters):  # declared from overrides (params file / -p)
        if name not in defaults and name not in shell_defaults and name not in _BUILTIN_PARAMETERS:
            raise ParameterError(name, f"unknown parameter for {node_key} (not a key of config/{package}.yaml)")
    if shell_defaults:  # the shell's own keys (executor): validated by ShellParams, declared, not the node's
        shell = {name: _plain(node.get_parameter(name).value) if node.has_parameter(name) else value
                 for name, value in shell_defaults.items()}
        dataclass_from_dict(ShellParams, {**dataclass_to_dict(_SHELL_DEFAULTS), **shell})
        for name, value in shell.items():
            if node.has_parameter(name):
                node.undeclare_parameter(name)
            tp, spec = _SHELL_SPECS[name]
            node.declare_parameter(name, value, describe(name, tp, spec), ignore_override=True)
    if schema is None and not with_vehicle:
        for name, value in defaults.items():
            if not node.has_parameter(name):
                node.declare_parameter(name, value)
        return unflatten({name: _plain(node.get_parameter(name).value) for name in defaults})
    merged = {name: _plain(node.get_parameter(name).value) if node.has_parameter(name) else value
              for name, value in defaults.items()}
    values, specs = _validated(unflatten(merged), _schema_blocks(schema, with_vehicle), strict=schema is not None)
    for name, value in values.items():
        if node.has_parameter(name):  # declared from an override without a descriptor: declare it again
            node.undeclare_parameter(name)
        tp, spec = specs[name]
        node.declare_parameter(name, value, describe(name, tp, spec), ignore_override=True)
    return unflatten(values)


_SHELL_SPECS = parameter_specs(ShellParams)
_SHELL_DEFAULTS = ShellParams(executor=FALLBACK_EXECUTOR, lock_memory=False, realtime_priority=0, cpu_affinity="")


def _schema_blocks(schema: type | Mapping[str, type] | None, with_vehicle: bool) -> dict[str, type]:
    blocks = dict(schema) if isinstance(schema, Mapping) else ({} if schema is None else {"": schema})
    if with_vehicle:
        blocks["vehicle"] = VehicleParams
    return blocks


def _validated(nested: dict[str, Any], blocks: dict[str, type],
               strict: bool = True) -> tuple[dict[str, Any], dict[str, tuple]]:
    """Flat validated values and ``{name: (type, spec)}`` of every parameter of the schema ``blocks``."""
    values: dict[str, Any] = {}
    specs: dict[str, tuple] = {}
    rest = {k: v for k, v in nested.items() if k not in blocks}
    if rest and "" not in blocks:
        if strict:
            raise ParameterError(sorted(rest)[0], f"unknown key (valid blocks: {', '.join(sorted(blocks))})")
        values.update(flatten(rest))  # no schema for these: declared as given, without metadata
        specs.update({name: (None, None) for name in flatten(rest)})
    for block, cls in blocks.items():
        prefix = f"{block}." if block else ""
        if block and block not in nested:
            raise ParameterError(block, "missing")
        obj = dataclass_from_dict(cls, nested[block] if block else rest, prefix=prefix)
        values.update(flatten(dataclass_to_dict(obj), prefix))
        specs.update(parameter_specs(cls, prefix))
    return values, specs


def vehicle_parameters(values: dict[str, Any]) -> VehicleParams:
    """The airframe from the declared ``vehicle.*`` parameters (see ``with_vehicle``)."""
    return vehicle_from_section(values)


def typed_parameters(values: dict[str, Any], cls: type, exclude: tuple[str, ...] = ("vehicle",)):
    """Validate the nested parameter values of a node into its core dataclass."""
    return dataclass_from_dict(cls, {k: v for k, v in values.items() if k not in exclude})


def control_qos(best_effort: bool = False) -> QoSProfile:
    """Control topics: keep-last 1 (latest wins); reliable unless a real-time link asks best-effort."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def status_qos() -> QoSProfile:
    """Status, risk and diagnostics: reliable, a short history so late readers see the last few."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


# rcl command-line options that take the next argument (skipped when looking for params files and -p rules).
_ROS_OPTIONS_WITH_ARGUMENT = {"-r", "--remap", "-e", "--enclave", "--log-level", "--log-config-file",
                              "--log-file-name"}


def ros_command_line_parameters(argv: list[str]) -> tuple[list[str], list[str]]:
    """``(params files, -p rules)`` of the ``--ros-args`` blocks of ``argv``, in order (as rcl reads them)."""
    files: list[str] = []
    rules: list[str] = []
    in_ros, i = False, 0
    while i < len(argv):
        a = argv[i]
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a == "--params-file":
            if i + 1 < len(argv):
                files.append(argv[i + 1])
            else:
                raise ParameterError("--params-file", "no file path after it")
            i += 1
        elif in_ros and a in ("-p", "--param"):
            if i + 1 < len(argv):
                rules.append(argv[i + 1])
            else:
                raise ParameterError(a, "no NAME:=VALUE after it")
            i += 1
        elif in_ros and a in _ROS_OPTIONS_WITH_ARGUMENT:
            i += 1
        i += 1
    return files, rules


def check_ros_command_line(argv: list[str]) -> None:
    """Raise :class:`ParameterError` (naming the file or key) for what rcl would fail to parse in ``argv``."""
    files, rules = ros_command_line_parameters(argv)
    for f in files:
        check_ros_params_file(f)
    for r in rules:
        check_ros_parameter_override(r)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


@contextlib.contextmanager
def _stderr_captured():
    """Collect what C code writes to fd 2 (rcl's own '[ERROR] [rcl]: ...' lines) into a list of lines."""
    lines: list[str] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(tmp.read().decode(errors="replace").splitlines())


def _fatal(message: str) -> int:
    print(f"[FATAL] {_one_line(message)}", file=sys.stderr, flush=True)
    return EXIT_BAD_PARAMETERS


def _init_rclpy(args: list[str] | None) -> None:
    """rclpy.init, with rcl's own error lines kept off stderr (the caller reports the failure in one line)."""
    with _stderr_captured() as captured:
        try:
            rclpy.init(args=args)
        except _rclpy.RCLError:
            captured.clear()  # rcl's "[ERROR] [rcl]: Failed to parse global arguments": the caller says why
            raise
    for line in captured:  # a successful init may warn: pass it on
        print(line, file=sys.stderr)


def _rcl_reason(exc: Exception) -> str:
    """rcl's error without its source locations (', at /project/src/parse.c:435')."""
    text = _one_line(str(exc)).replace("failed to initialize rcl: ", "")
    return text.split(", at /")[0]


SHUTDOWN_RACE_S = 2.0  # the longest a signal's context shutdown may trail a failed take in run_node


def _context_shut_down_within(deadline_s: float, context=None) -> bool:
    """True once the context (rclpy's default: None) is shut down, polling until ``deadline_s`` (steady clock)."""
    end = time.monotonic() + deadline_s
    while rclpy.ok(context=context):
        if time.monotonic() >= end:
            return False
        time.sleep(0.01)
    return True


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Standard main(): init, build the node, spin the executor it asks for, shut down cleanly.

    The executor is the node's ``executor`` parameter (package YAML, ``-p executor:=events``;
    :func:`node_executor_kind`). Bad parameters exit with status 2 and one line on stderr naming the key or
    the file: the command line's params files and ``-p`` rules are checked before rcl parses them
    (:func:`check_ros_command_line`), anything else rcl refuses while initialising is reported in one line
    too, and a :class:`ParameterError` while building the node (the package YAML, the overrides, a missing
    bag...). SIGINT / SIGTERM shut the node down with exit status 0, whichever the executor.
    """
    return run_nodes([factory], args)


def run_nodes(factories: list[Callable[[], Node]], args: list[str] | None = None,
              after_start: Callable[[list[Node]], None] | None = None) -> int:
    """:func:`run_node` for several nodes in one process, one context and ONE executor (btc_bringup's
    graph_container): they must ask for the same executor (else exit status 2 naming both). ``after_start``
    gets the nodes once they are built, before spinning."""
    try:
        check_ros_command_line(list(sys.argv if args is None else args))
    except ParameterError as exc:
        return _fatal(f"invalid parameters: {exc}")
    try:
        _init_rclpy(args)
    except _rclpy.RCLError as exc:  # the command line rcl could not parse
        return _fatal(f"invalid ROS arguments: {_rcl_reason(exc)}")
    nodes: list[Node] = []
    executor = None
    try:
        for factory in factories:
            nodes.append(factory())
        kinds = {node.get_name(): node_executor_kind(node) for node in nodes}
        if len(set(kinds.values())) > 1:
            raise ParameterError(EXECUTOR_PARAMETER, "the nodes of one process share one executor, but they ask "
                                 f"for {', '.join(f'{n}: {k}' for n, k in kinds.items())}")
        executor = make_executor(next(iter(kinds.values())))
        _apply_realtime(nodes)
        for node in nodes:
            executor.add_node(node)
        if after_start is not None:
            after_start(nodes)
        spin(executor)
    except ParameterError as exc:
        return _fatal(f"invalid parameters: {exc}")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # rclpy's signal handler shuts the context down while the executor may be taking a ready message: the
        # take then fails in pybind ("Unable to convert call argument"). After that shutdown it is the shutdown.
        # The handler runs in rclpy's deferred signal thread, so the context may still read ok here for a moment
        # (a CI run: the take failed, rclpy.ok() was still true, the recorder exited 1 after closing its bag):
        # wait for the shutdown with a deadline; an error with no shutdown behind it is raised after it.
        if not _context_shut_down_within(SHUTDOWN_RACE_S):
            raise
    finally:
        if executor is not None:
            for node in nodes:
                executor.remove_node(node)
            executor.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    return 0


def node_realtime_request(node: Node) -> RealtimeRequest:
    """The real-time practice ``node`` asks for (its shell parameters; none declared: nothing)."""
    def value(name: str, default):
        return node.get_parameter(name).value if node.has_parameter(name) else default

    return RealtimeRequest(bool(value("lock_memory", False)), int(value("realtime_priority", 0)),
                           parse_cpu_list(str(value("cpu_affinity", ""))))


def _apply_realtime(nodes: list[Node]) -> None:
    """Apply the nodes' one real-time request to this process (they share it: else ParameterError)."""
    requests = {node.get_name(): node_realtime_request(node) for node in nodes}
    if len(set(requests.values())) > 1:
        raise ParameterError("lock_memory", "the nodes of one process share its real-time settings, but they ask "
                             f"for {', '.join(f'{n}: {r.describe()}' for n, r in requests.items())}")
    request = next(iter(requests.values()))
    if not request.anything:
        return
    applied, warnings = apply_realtime(request)
    logger = nodes[0].get_logger()
    for text in warnings:
        logger.warning(text)
    if applied:
        logger.info("real time: " + ", ".join(applied))


def wall_time_s() -> float:
    return time.monotonic()

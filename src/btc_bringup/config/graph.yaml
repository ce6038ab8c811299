# The BTC node graph: sim -> odom -> risk frontend / controller -> motor_cmd -> sim.
# Used by `launch_graph` (this repository's launcher) and by launch/btc_graph.launch.py on a real
# Jazzy install. params_files entries 'pkg:path' are relative to that package's share directory.
# For hardware, drop sim_node and start mocap_node (odometry from motion capture) + mavlink_bridge.
# Every node runs in `namespace` and uses relative names (odom -> /btc/odom); another vehicle on the
# same DDS domain is this graph under another namespace (launch_graph --namespace uav2). /clock is global;
# two simulated vehicles (two lockstep sims, two sim times) each keep their own: --remap /clock:=clock.
namespace: btc
use_sim_time: true
# After each node is up, let DDS match its subscriptions before the next one starts (the lockstep sim
# starts moving as soon as the controller answers; the risk node must already hear both of its inputs).
settle_s: 0.2
# one_process: true runs the nodes that name a `plugin` (their node class) in ONE process, graph_container
# (like a ROS 2 component container: one rclpy context, one executor; messages between them are delivered
# inside the process by the RMW, Fast DDS intra-process). Names, namespace, params files, overrides and
# remaps stay each node's own. The executor is the nodes' `executor` parameter (package YAMLs, default
# events; the nodes of one process must agree): launch_graph --executor single. false: a process per node
# (a node that crashes takes only itself down; each node gets its own core). launch_graph --one-process.
one_process: false
# nice: the flight-critical nodes run above background work (nice 0) on a busy onboard computer: at equal
# priority two busy processes on 2 cores starve the risk node for > 100 ms now and then (DEGRADED; see
# bench/bench_soak.py). Negative values need CAP_SYS_NICE (root, or `setcap cap_sys_nice`); without it the
# nodes run at 0 and say so in their log. `ros2 run` users: `nice -n -10 ros2 run ...`, or chrt / systemd.
nodes:
  - name: sim_node
    package: btc_dynamics_sim
    executable: sim_node
    plugin: btc_dynamics_sim.sim_node:SimNode
    nice: -10
    params_files: ["btc_dynamics_sim:config/btc_dynamics_sim.yaml"]
    parameters: {lockstep: true}
    ready_topics: [/clock, odom]
  - name: risk_node
    package: btc_frontend
    executable: risk_node
    plugin: btc_frontend.risk_node:RiskNode
    nice: -10
    params_files: ["btc_frontend:config/btc_frontend.yaml"]
    ready_topics: [risk]
  - name: controller_node
    package: btc_controller
    executable: controller_node
    plugin: btc_controller.controller_node:ControllerNode
    nice: -10
    params_files: ["btc_controller:config/btc_controller.yaml"]
    parameters: {node.sync_risk: true}
    ready_topics: [motor_cmd, controller_state]

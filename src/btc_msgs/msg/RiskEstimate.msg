# Loss-of-control risk predicted by the learned frontend (btc_frontend risk_node).
# Stamp: time of the newest input sample in the window (odometry time).
std_msgs/Header header

# Calibrated probability in [0, 1] that control is lost within the model's horizon:
# - a 1-output model (the paper's frontend): P(roll-over), what supervisor.decision = paper thresholds;
# - a 2-output model (the flip decision): P(LOC | no flip), loss of control if the vehicle does not flip now.
float32 probability

# 2-output model only: calibrated P(LOC | flip now) in [0, 1], loss of control if the flip starts now.
# NaN means absent (a 1-output model); any other value outside [0, 1] (inf included) is invalid and the
# controller rejects the message like an invalid probability. The IDL has no NaN default: a publisher of
# a 1-output risk must set NaN itself (0.0, the default, would read as "flipping is safe").
# supervisor.decision = advantage flips on probability - probability_flip (btc_controller supervisor).
float32 probability_flip

# Model identifier, e.g. "gru_attention" (the shipped model's name and version).
string model_name

# Length of the input window, s (1.0 for 100 steps at 10 ms).
float32 window_length_s

# Number of samples in the window.
uint32 window_samples

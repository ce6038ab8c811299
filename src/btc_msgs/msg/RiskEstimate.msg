# Roll-over (loss-of-control) risk predicted by the learned frontend.
# Stamp: time of the newest input sample in the window (odometry time).
std_msgs/Header header

# Calibrated probability in [0, 1] that control is lost within the model's horizon.
float32 probability

# Model identifier, e.g. "gru_attention" (the shipped model's name and version).
string model_name

# Length of the input window, s (1.0 for 100 steps at 10 ms).
float32 window_length_s

# Number of samples in the window.
uint32 window_samples

# Gait figures over a sliding window (same definitions as the offline analysis, docs/analysis.md).
std_msgs/Header header

float64 speed                  # mean forward CoM speed over the window [m/s]
float64 impulse_per_distance   # sum of brake impulse in the window / distance travelled [N*m*s/m]
float64 hop_frequency          # brakes per second in the window [Hz]
uint32 hops                    # brakes in the window
float64 window                 # window length actually covered [s]

# A reading of the distance travelled: odometer or trip meter.
std_msgs/Header header
float64 distance     # m
float64 resolution   # m, the smallest step the reference can show (0 if unknown)
string source

# A reading of the vehicle's speed from a reference (speedometer, OBD-II, GPS).
std_msgs/Header header
float64 speed        # m/s
float64 resolution   # m/s, the smallest step the reference can show (0 if unknown)
string source        # who produced it: "operator", "elm327", "nmea", "simulator", ...

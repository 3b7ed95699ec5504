# A mark on the session's timeline: a phase, a calibration position, a note or a gap.
std_msgs/Header header
string kind          # "phase", "position", "note", "gap", ...
string label         # e.g. "static", "cruise", "x_up", "z_down"
string text          # free text

# The untouched byte stream read from a device port.
std_msgs/Header header
string port
uint8[] data

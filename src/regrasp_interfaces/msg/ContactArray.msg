# The contacts the hand felt at one instant, and which links were watching.
std_msgs/Header header
Contact[] contacts
# Every link whose torque guard was active: a link listed here and absent from
# contacts is a no-contact observation (evidence too).
string[] observed_links

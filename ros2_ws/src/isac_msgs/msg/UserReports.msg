# The user reports the UAV received at one instant (published on isac/users by the world node).
std_msgs/Header header                 # stamp: receipt time (sim time); frame_id "map"
UserReport[] reports                   # one per user that reported at this instant (dropouts omitted)

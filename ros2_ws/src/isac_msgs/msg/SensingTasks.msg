# The active sensing tasks (latched on isac/sensing/tasks by the planner, which owns them).
std_msgs/Header header                 # stamp: when the set last changed (sim time); frame_id "map"
SensingTask[] tasks

# Per-slot beams of a whole plan (Algorithm 1 output). Latched on /isac/plan/beamforming.
std_msgs/Header header
string scheme                     # "P0" / "P1" / "P2"
SlotBeamforming[] slots           # one per slot, in slot order

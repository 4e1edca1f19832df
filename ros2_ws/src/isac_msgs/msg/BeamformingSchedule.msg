# Per-slot beams of a whole plan (Algorithm 1 output). Latched on /isac/plan/beamforming.
std_msgs/Header header
string scheme                     # "P0" / "P1" / "P2"
SlotBeamforming[] slots           # one per slot, in slot order
uint32 revision                   # plan revision: 0 the initial plan, r > 0 the r-th receding-horizon replan
uint32 first_slot                 # slot boundary (zero-based slot index) from which this revision is in force;
                                  # 0 for revision 0. A revision r > 0 covers slots first_slot .. P-1 only
                                  # (slots first_slot .. P-1, each with its absolute slot index)

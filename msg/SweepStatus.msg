# Progress of an identification sweep.

uint8 IDLE=0             # no sweep has run yet
uint8 RUNNING=1          # excitation is being sent
uint8 DONE=2             # finished; the estimate was published on frequency_response
uint8 FAILED=3           # ended by a fault (timeout, rejected block, bad data); see message
uint8 ABORTED=4          # ended on request or by shutdown

std_msgs/Header header   # stamp: time of this status; frame_id: identifier node
uint32 sweep_id          # sweep this status belongs to, > 0
uint8 state              # one of the constants above
float32 progress         # fraction of the excitation acknowledged by measurements, in [0, 1]
string message           # human-readable detail, empty when there is nothing to say
string excitation        # multisine or chirp: what the sweep plays
uint32 channels          # number of driven inputs
uint32 cycle_samples     # samples of one excitation cycle (multisine period, one chirp)
uint32 transient_periods # leading cycles the estimate discards
uint64 total_samples     # samples of the whole sweep

# What the amplifier did to the drive of one stream (a sweep): published after each block
# in which it held samples at a hard voltage limit or back by the slew rate.
std_msgs/Header header       # stamp of the report
uint32 sweep_id              # sweep the blocks belong to (0: not a sweep)
uint64 samples               # samples driven so far in this stream, per channel
uint64 clipped_samples       # samples held at a hard voltage limit so far, all channels
uint64 slew_limited_samples  # samples held back by the slew rate so far, all channels

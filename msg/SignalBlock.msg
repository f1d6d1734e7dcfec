# A block of sampled signals on one or more channels, all at one sample rate.
# Simulated time of sample k of this block is (first_sample + k) / sample_rate seconds.
# Consecutive blocks of one stream are contiguous: the next first_sample equals this
# first_sample + len(data) / channels. A gap or an overlap is a fault.

std_msgs/Header header   # stamp: simulated time of the first sample; frame_id: name of the source
uint32 sweep_id          # sweep that produced this block; 0 outside a sweep
uint64 first_sample      # index of the first sample of this block in its stream (samples since start)
float64 sample_rate      # sample rate of every channel, in Hz (samples per second), > 0
uint32 channels          # number of channels C, >= 1; len(data) is a multiple of C
string[] channel_names   # C channel names (for example section_1 .. section_5), or empty
string unit              # SI unit of every sample: V for voltages, m for displacement
float64[] data           # samples, sample-major: data[k * channels + c] is sample k of channel c

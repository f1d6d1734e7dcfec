"""ROS 2 nodes of the suite, one module per node."""

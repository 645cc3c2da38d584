"""ROS 2 robots running rmw_zenoh: the wire layout, the hub and the source."""

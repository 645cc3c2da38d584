"""ROS 2 bags (rosbag2, MCAP storage): the bag's metadata, CDR decoding and the source."""

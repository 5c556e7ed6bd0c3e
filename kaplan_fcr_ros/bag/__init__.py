"""rosbag2 bags with MCAP storage (write and read) and the TSO CSV exchange format."""

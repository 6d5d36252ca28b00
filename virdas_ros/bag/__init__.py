"""rosbag2-compatible MCAP recordings: schemas, QoS metadata, writer, tolerant reader, info, recovery, playback timing."""

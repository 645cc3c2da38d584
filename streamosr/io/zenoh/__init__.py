"""Live streams over zenoh: key layout, session configuration, the hub, source, sink and publisher."""

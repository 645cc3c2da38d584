"""The Foxglove WebSocket live view: the shared server and the sink."""

"""isac_live: the running graph served to Foxglove over WebSocket."""

"""The web console: one more bus client that serves a single page and bridges the bus to the
browser over a WebSocket, plus the live bus for the Foxglove app (docs/console.md)."""

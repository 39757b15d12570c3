"""Integration tests: real Zenoh sessions in separate OS processes on loopback."""

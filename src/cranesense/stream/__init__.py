"""The real-time service: the UDP protocol, per-crane sessions, the sensor emulator."""

"""MAVLink-facing code of the onboard side: message types, sans-I/O protocol state machines."""

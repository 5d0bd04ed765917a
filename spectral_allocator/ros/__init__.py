"""The team's wire contract, shared by every node: QoS profiles, mission message schemas,
message <-> array conversions and the node runner."""

"""ROS 2 plumbing shared by the nodes and the tools: topic contract, QoS, diagnostics, spin/signal helper, CDR decoding, entry points, trace points, config lookup."""

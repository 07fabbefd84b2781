"""The learned policy: input features (``features``), the network (``policy``), MC-dropout
uncertainty (``uncertainty``), supervised training and validation (``training``), the
background trainer process (``trainer``), versioned checkpoints (``checkpoint``) and the
runtime that wires them for the daemon (``policy_runtime``)."""

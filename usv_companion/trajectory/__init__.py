"""Time-parameterised reference paths: p_d(t) and its derivatives."""

"""The paper's comparison controllers and PX4's own, each behind :class:`OuterLoopController`."""

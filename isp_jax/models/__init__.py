"""Error models: η (eq. 34), the exact kinematic chain, the term catalog."""

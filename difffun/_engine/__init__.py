"""The simulation engine: the one call to diffrax (solve), the drives and their
signals, simulate/plan, slack events, the power audit, closed-loop drives and the
Solution."""

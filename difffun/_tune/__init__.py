"""Tuning by gradient descent through the solve (optax): the one loop (loop.py) and
the tuners on it, motion laws (tune.py) and closed-loop gains (gains.py); the crane's
gain tuning (difffun/crane/_tune.py) runs on the same loop."""

"""Learning laws (P/D/PD/PID-type, gradient, norm-optimal, Newton, constrained)."""

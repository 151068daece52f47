"""Logged trials: flight-log readers, the trial format, resampling and exports."""

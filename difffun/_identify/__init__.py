"""Grey-box identification from logs: log files, smoothing-spline inputs, the fit and
its statistics."""

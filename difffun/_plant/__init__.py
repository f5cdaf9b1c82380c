"""Pure physics of the funicular: parameters and presets, the three-body model, the
track profile and the drive train. No solver here."""

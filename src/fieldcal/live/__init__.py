"""Live calibration: a stream from the device fitted as it arrives, shown on a local page."""

"""The force stage of the two-camera paper: F/T samples labelled by the vision
system, the 3-layer feed-forward network that turns a stalled press's wrench
into the correction, and its baselines. No simulator here."""

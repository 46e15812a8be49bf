"""Images to spots: the background and noise maps, spot extraction and its PSF fit, and detection over a session's frames (in parallel), with the spots labelled by tracking."""

"""Tracking: motion prediction, feature correspondence with the predicted image, acquisition from the control field alone, each camera on its own, and the frame-by-frame tracker."""

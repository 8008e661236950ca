"""apriltag_tracker."""

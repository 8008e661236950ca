"""Tests of bringup: profiles, the supervisor over real processes, echo over real DDS."""

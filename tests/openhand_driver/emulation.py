"""Settings the tests of openhand_driver and reset_crane share for talking to the emulated bus."""

# ms; the emulator thread shares a loaded 2-core machine, so replies get a wider margin than
# the 16 ms dynamixel-sdk assumes (a hardware latency timer has nothing to do with it here).
LATENCY_MS = 40.0

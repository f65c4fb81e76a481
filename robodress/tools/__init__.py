"""Tools a person runs at the rig: find, number, calibrate and check Dynamixel servos.

Each module is a console script with a ``main(argv=None) -> int``:

- :mod:`~robodress.tools.scan` (``robodress-scan``): servos on a port across baud rates.
- :mod:`~robodress.tools.setup_servo` (``robodress-setup-servo``): id and baud of one servo.
- :mod:`~robodress.tools.calibrate` (``robodress-calibrate``): homing, range, direction.
- :mod:`~robodress.tools.check` (``robodress-check``): a hardware config against the bus.

Prompts live here only; the library functions they call take their answers as arguments.
Exit codes: 0 all good, 1 the tool ran and found a problem, 2 bad input (nothing moved),
130 interrupted.
"""

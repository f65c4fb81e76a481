"""``python -m robodress.hal.dynamixel.emulator FD``: the emulator process (started by Emulator)."""

import sys

from robodress.hal.dynamixel.emulator.server import serve_process

if __name__ == "__main__":
    serve_process(int(sys.argv[1]))

"""``python -m fes_gym.simulate``: an alias of ``kneefes simulate`` (``fes_gym.cli.simulate``), kept for scripts.
Library code never imports this module: it would shadow the function ``fes_gym.simulate``."""

import sys

from fes_gym.cli.common import run
from fes_gym.cli.simulate import main

if __name__ == "__main__":
    sys.exit(run(main, prog="python -m fes_gym.simulate"))

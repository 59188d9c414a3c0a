import sys

from fes_gym.cli.common import run
from fes_gym.identify.outputs import main

sys.exit(run(main, prog="python -m fes_gym.identify"))

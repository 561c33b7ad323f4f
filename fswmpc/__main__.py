import sys

from fswmpc.cli import main

sys.exit(main())

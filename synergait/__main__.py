import sys

from synergait.cli import main

sys.exit(main())

import sys

from pamtune.cli import main

sys.exit(main())

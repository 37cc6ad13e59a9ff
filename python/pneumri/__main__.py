import sys

from pneumri.cli import main

sys.exit(main())

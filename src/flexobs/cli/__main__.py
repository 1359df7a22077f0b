import sys

from flexobs.cli import main

sys.exit(main())

import sys

from clfluid.cli.main import main

sys.exit(main())

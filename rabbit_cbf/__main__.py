import sys

from rabbit_cbf.cli import main

sys.exit(main())

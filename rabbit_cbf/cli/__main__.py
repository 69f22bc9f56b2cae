"""`python -m rabbit_cbf.cli`: the same as `rabbit-cbf` (`rabbit_cbf.cli.main`)."""

import sys

from rabbit_cbf.cli import main

sys.exit(main())

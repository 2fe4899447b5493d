"""`python -m cli ...` is `gmpcc ...` (service processes are started this way)."""
import sys

from cli.main import main

sys.exit(main())

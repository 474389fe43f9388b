"""`python -m gcs` runs gcs-monitor."""

import sys

from gcs.cli import main

sys.exit(main())

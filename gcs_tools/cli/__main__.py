"""``python -m gcs_tools.cli``: the ``airship`` command."""

import sys

from gcs_tools.cli import main

sys.exit(main())

"""``python -m app.cli``: the same as ``viseme-studio``."""

import sys

from app.cli.main import main

sys.exit(main())

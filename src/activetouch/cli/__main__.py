"""``python -m activetouch.cli``, the same as ``python -m activetouch``."""

import sys

from . import main

sys.exit(main())

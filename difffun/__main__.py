"""``python -m difffun``: the ``difffun`` command."""

import sys

from ._cli import main

sys.exit(main())

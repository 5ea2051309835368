"""``python -m study.cli``: the ``duel2d-league`` command."""

import sys

from study.cli import main

sys.exit(main())

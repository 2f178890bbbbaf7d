"""``python -m taifric`` runs the command line (the same as the ``taifric`` script)."""
import sys

from .cli import main

sys.exit(main())

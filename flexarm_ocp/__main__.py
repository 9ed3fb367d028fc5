"""``python -m flexarm_ocp`` runs the ``flexarm`` command line."""
import sys

from .cli import main

sys.exit(main())

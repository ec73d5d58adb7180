"""``python -m qdtraj_maniskill.cli`` runs the ``qdtraj`` command."""

import sys

from qdtraj_maniskill.cli.commands import main

sys.exit(main())

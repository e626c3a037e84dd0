"""``python -m stages.synthesize``: the DVC stage."""

import logging

from stages.synthesize import main

logging.basicConfig(level=logging.INFO)
main()

"""Runs the thesis campaign's command line (``python3 -m drivers.thesis``)."""
import sys

from drivers.thesis.driver import main

sys.exit(main())

import sys
from pathlib import Path

# The tests import helpers from their own folder (tests/led_helpers.py).
sys.path.insert(0, str(Path(__file__).parent))

"""`python -m ipc_control.demo` runs the demo."""
import sys

from ipc_control.demo.run import main

sys.exit(main())

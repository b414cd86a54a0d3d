"""The onboard service: sans-I/O core (`core.py`) and its asyncio shell (`runner.py`)."""

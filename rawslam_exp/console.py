"""One shared rich console (progress bars and the config tree write through it)."""
from rich.console import Console

console = Console(stderr=True, highlight=False)

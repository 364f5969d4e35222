"""Publishing on the web: ``cbm export --format web`` (:mod:`.site`, :mod:`.planes`), the page it
ships (``static/``: index.html and its ES modules), and ``cbm serve`` (:mod:`.serve`)."""

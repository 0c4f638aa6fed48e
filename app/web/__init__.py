"""The HTML pages: Jinja2 templates over the JSON API (``templates/`` and ``static/`` here)."""

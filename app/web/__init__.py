"""The HTML pages: Jinja2 templates over the JSON API (``app/web/templates``, ``app/web/static``)."""

"""Test and benchmark support that is not product: drivers of third-party importers."""

"""The browser gallery of photograph-against-render comparisons (`swatchlab serve`)."""

from web.app import create_app

__all__ = ["create_app"]

"""Visual failure inspection of evaluated runs with rerun (``adapt inspect``)."""

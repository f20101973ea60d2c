"""The end-to-end pipeline: flight logs -> rotor map -> PWA rate model -> verification -> report."""

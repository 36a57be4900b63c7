"""The viser web UI: label clips, upload and rank demonstrations, watch training."""

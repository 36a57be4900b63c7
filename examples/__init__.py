"""Examples: small environments taught end to end (README "Teach your own environment")."""

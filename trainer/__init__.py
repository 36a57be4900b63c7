"""LEOPARD reward learning, agents, environments and the trainer daemon."""

"""e2eplan: learned, map-free quadrotor planning with an embedded MINCO optimizer."""

__version__ = "0.1.0"

"""plumecosim: co-simulation of autonomous ocean-plume tracking with an unmanned surface vessel."""

__version__ = "0.1.0"

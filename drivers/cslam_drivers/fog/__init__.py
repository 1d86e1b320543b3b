"""Fibre-optic gyros and IMUs: KVH DSP-1750/1760 binary output."""

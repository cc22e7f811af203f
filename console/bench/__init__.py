"""Benchmarks behind ``mipexo bench``: tick cost, the live console, the CAN round trip."""

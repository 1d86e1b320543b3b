"""Doppler velocity logs: Teledyne RDI PD0 and PD6, Water Linked DVL-A50/A125 JSON."""

"""Foundations every layer shares: errors, records, profiles, geometry, units."""

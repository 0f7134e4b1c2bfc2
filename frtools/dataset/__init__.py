"""Logs to Parquet sample tables (DESIGN.md section 5)."""

"""drive_can"""

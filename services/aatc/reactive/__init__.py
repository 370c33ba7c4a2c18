"""reactive"""

"""telesdm.client"""

"""telesdm.server"""

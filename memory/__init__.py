"""telesdm.memory"""

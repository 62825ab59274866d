"""hapticalign.daemon"""

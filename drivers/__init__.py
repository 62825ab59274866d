"""hapticalign.drivers"""

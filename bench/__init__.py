"""hapticalign.bench"""

"""hapticalign.models"""

def main():
    import citlalli.models, citlalli.sim
    print(citlalli.models.__file__, citlalli.sim.__file__)

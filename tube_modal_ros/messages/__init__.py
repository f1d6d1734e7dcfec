"""The suite's messages as the core's objects: conversion both ways, and rosbag2 bags.

Between the nodes and the core: it imports the core and the runtime's interfaces, and
nothing below it imports it.
"""

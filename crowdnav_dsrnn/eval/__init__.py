"""Evaluation: the paper's protocol, shipped models, the report and the deployment experiment.

=====================  ==========================================================================
module                 concern
=====================  ==========================================================================
``evaluate``           the protocol: a method on an experiment's test cases -> summary JSON
``record``             one episode with full snapshots (figures, GIFs, ``crowdnav sim``)
``curves``             a run's training curve (``progress.csv``) as a figure
``registry``           the paper's grid: experiments, methods, model and result file of each
``shipping``           ``crowdnav export``; shipped-model records; evaluating the stale ones
``tables``             the report's markdown tables (and reading a table's cells back)
``figures``            the report's figures: Fig. 5 / 6 / 7, validation curves of the shipped models
``readme``             ``results/README.md`` and the generated blocks of the repository's README
``report``             ``crowdnav report``: writes all of it, never losing a measured cell
``deploy``             the TurtleBot deployment evaluation (``crowdnav deploy``) and its tables
``perception_fit``     the sensing model fitted to perception_node (``crowdnav perception-fit``)
``perception_metric``  perceived humans against the ground truth (``crowdnav graph --perception``)
=====================  ==========================================================================
"""

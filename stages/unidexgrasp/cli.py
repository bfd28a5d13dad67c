"""`workflow import-meshes DIR [--name NAME]`: a mesh folder becomes a cached dataset artifact
(the `dataset` stage with source "folder"); prints what was imported and what was skipped, why."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub) -> None:
    from artifacts.store import add_store_arg

    p = sub.add_parser("import-meshes", help="import a folder of OBJ/STL/PLY/GLB meshes (category = sub-folder) "
                                              "as a dataset artifact")
    add_store_arg(p)
    p.add_argument("folder", metavar="DIR", type=Path)
    p.add_argument("--name", default=None, help="label of the dataset node (default: import.<DIR name>)")
    p.add_argument("--scales-per-mesh", type=int, default=1, help="distinct scales per mesh (default 1)")
    p.add_argument("--test-seen-fraction", type=float, default=0.0,
                   help="fraction of each category's meshes put in test_seen (default 0)")
    p.add_argument("--unseen", nargs="*", default=[], metavar="CATEGORY",
                   help="categories (sub-folders) whose meshes all go to test_unseen")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from artifacts.store import Store
    from stages.unidexgrasp.dataset import DatasetParams, dataset_stage, with_folder_hash
    from workflow.graph import Graph

    folder = args.folder.resolve()
    params = with_folder_hash(DatasetParams(source="folder", folder=str(folder), seed=args.seed,
                                            scales_per_mesh=args.scales_per_mesh,
                                            folder_test_seen_fraction=args.test_seen_fraction,
                                            folder_unseen_categories=tuple(args.unseen)))
    g = Graph(Store(args.store))
    node = g.node(dataset_stage, params, label=args.name or f"import.{folder.name}")
    summary = g.result(node)
    report = summary["import"]
    print(f"dataset {node.key[:12]} ({node.label}): {summary['n_objects']} objects from {report['imported']} of "
          f"{report['files']} files; splits {summary['splits']}")
    for r in report["repaired"]:
        print(f"  repaired {r['file']}: {'; '.join(r['notes'])}")
    for s in report["skipped"]:
        print(f"  skipped  {s['file']}: {s['reason']}")
    if report["skipped"]:
        print(f"{len(report['skipped'])} file(s) skipped")
    return 0 if summary["n_objects"] else 1

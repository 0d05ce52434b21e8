//! std half shared by the sccn runners: model packages, cameras, BOP datasets, images, meshes, pictures, CLI.

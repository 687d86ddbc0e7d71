//! `layerguard-viewer`: the live 3D view of the cell for Foxglove and Lichtblick.

fn main() -> std::process::ExitCode {
    layerguard_runtime::service_main(
        layerguard_viewer::NAME,
        "Serves the cell's clouds, defect markers, TCP and alerts over the Foxglove WebSocket protocol.",
        layerguard_viewer::run,
    )
}

//! Builds the small C part of the frames stage (`src/frames/jpeg_rows.c`:
//! decoding chosen rows of a JPEG with the system's libjpeg-turbo, whose
//! `jpeg_skip_scanlines` it needs: 1.5 or later; Debian 12 has 2.1.5, the
//! libjpeg62-turbo that OpenCV's imgcodecs links there too) and links it.

fn main() {
    println!("cargo:rerun-if-changed=src/frames/jpeg_rows.c");
    cc::Build::new()
        .file("src/frames/jpeg_rows.c")
        .warnings(true)
        .extra_warnings(true)
        .compile("swarmrig_jpeg_rows");
    println!("cargo:rustc-link-lib=jpeg");
}

// What the views need to know about the browser's WebGL.

// Whether WebGL runs on the CPU (SwiftShader, llvmpipe: headless CI, remote
// desktops), where each frame costs the CPU: the views then draw less and
// turn multisampling off.  Decided on a scratch canvas, since a canvas keeps
// the first context it is given.
export function isSoftwareGL() {
  const gl = document.createElement("canvas").getContext("webgl");
  if (!gl) return true;
  const ext = gl.getExtension("WEBGL_debug_renderer_info");
  const name = ext ? String(gl.getParameter(ext.UNMASKED_RENDERER_WEBGL)) : "";
  gl.getExtension("WEBGL_lose_context")?.loseContext();
  return /swiftshader|llvmpipe|software|softpipe/i.test(name);
}

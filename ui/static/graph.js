// The instruction graph as the server draws it (graph/render.py's SVG, one `g.node` with
// id="v<N>" per vertex, `.current` on the vertex about to run or just added, `.visited` on the
// path taken), inlined so the page can style and scroll it. Zoom: the buttons, ctrl + wheel, or
// + / - / 0 on the focused graph. By default a graph is drawn at least at its natural size (a
// small one grows to the box's width, up to FIT_MAX) and the box scrolls; "fit" shrinks it to
// the box's width. The current vertex is scrolled into view, so a graph of 50 vertices stays
// readable while it runs.

const STEP = 1.25;
const FIT_MAX = 1.5;  // the largest scale "fit" uses (px per SVG unit)

export class GraphView {
  constructor(box, {zoomIn, zoomOut, zoomFit}) {
    this.box = box;
    this.svg = null;
    this.scale = null;  // null: the default size (natural size or more), else px per SVG unit
    this.currentId = null;
    zoomIn.addEventListener("click", () => this.zoom(STEP));
    zoomOut.addEventListener("click", () => this.zoom(1 / STEP));
    zoomFit.addEventListener("click", () => { this.scale = this.fitScale(); this.layout(); });
    box.addEventListener("wheel", (event) => {
      if (!event.ctrlKey) return;
      event.preventDefault();
      this.zoom(event.deltaY < 0 ? STEP : 1 / STEP);
    }, {passive: false});
    box.addEventListener("keydown", (event) => {
      if (event.key === "+" || event.key === "=") this.zoom(STEP);
      else if (event.key === "-") this.zoom(1 / STEP);
      else if (event.key === "0") { this.scale = null; this.layout(); }
      else return;
      event.preventDefault();
    });
    new ResizeObserver(() => { if (this.scale === null) this.layout(); }).observe(box);
  }

  /** Show this SVG text (or nothing); returns the id of the `.current` node, or null. */
  show(svgText) {
    if (!svgText) {
      this.box.replaceChildren();
      this.svg = null;
      this.currentId = null;
      return null;
    }
    const parsed = new DOMParser().parseFromString(svgText, "image/svg+xml");
    const svg = parsed.documentElement;
    if (svg.nodeName !== "svg") throw new Error("the graph is not an SVG picture");
    const {width, height} = size(svg);
    svg.removeAttribute("width");
    svg.removeAttribute("height");
    if (!svg.getAttribute("viewBox")) svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
    svg.setAttribute("role", "img");
    this.natural = {width, height};
    const scrollTop = this.box.scrollTop, scrollLeft = this.box.scrollLeft;
    this.svg = document.importNode(svg, true);
    this.box.replaceChildren(this.svg);
    this.layout();
    this.box.scrollTop = scrollTop;
    this.box.scrollLeft = scrollLeft;
    const current = this.svg.querySelector("g.node.current, g.current");
    const id = current ? current.id : null;
    if (current && id !== this.currentId) this.reveal(current);
    this.currentId = id;
    return id;
  }

  /** Scrolls the box (only the box, never the page) so that `node` is in view, centred. */
  reveal(node) {
    const box = this.box.getBoundingClientRect();
    const at = node.getBoundingClientRect();
    if (at.top < box.top || at.bottom > box.bottom) {
      this.box.scrollTop += at.top - box.top - (box.height - at.height) / 2;
    }
    if (at.left < box.left || at.right > box.right) {
      this.box.scrollLeft += at.left - box.left - (box.width - at.width) / 2;
    }
  }

  zoom(factor) {
    if (!this.svg) return;
    this.scale = Math.min(8, Math.max(0.1, this.effectiveScale() * factor));
    this.layout();
  }

  fitScale() {
    const width = this.box.clientWidth - 8;
    return Math.min(FIT_MAX, Math.max(0.1, width / (this.natural ? this.natural.width : 1)));
  }

  effectiveScale() {
    return this.scale !== null ? this.scale : Math.max(1, this.fitScale());
  }

  layout() {
    if (!this.svg || !this.natural) return;
    const scale = this.effectiveScale();
    this.svg.style.width = `${this.natural.width * scale}px`;
    this.svg.style.height = `${this.natural.height * scale}px`;
  }
}

/** The picture's size in SVG units: its viewBox, else its width/height (graphviz says pt). */
function size(svg) {
  const box = (svg.getAttribute("viewBox") || "").trim().split(/[\s,]+/).map(Number);
  if (box.length === 4 && box.every(Number.isFinite) && box[2] > 0) return {width: box[2], height: box[3]};
  const number = (value) => parseFloat(value || "") || 100;
  return {width: number(svg.getAttribute("width")), height: number(svg.getAttribute("height"))};
}
